//! The fast path allocates nothing once warm: a frame of the size seen
//! before goes through normalisation, the network and the softmax in the
//! model's own buffers. Counted by a global allocator that tallies every
//! allocation of this test process (one test only, so nothing else runs
//! beside it).
//!
//! The frames are at the network's input size. A larger frame is first
//! resized by `fast_image_resize`, which builds its filter coefficients on
//! every call (about 200 small allocations a frame); that is the
//! preprocessing's, not the network's.

mod isa;

use candle_core::Device;
use exohal_candle::model::{Engine, EngineChoice, IsaChoice, MetaKeys, ModelMeta, TerrainModel};
use exohal_core::{Frame, PixelFormat};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator, counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_warm_fast_path_allocates_nothing_per_frame() {
    // One variant after the other: the counter is the process's.
    for isa in isa::variants() {
        warm_frames_allocate_nothing(isa);
    }
}

fn warm_frames_allocate_nothing(isa: exohal_candle::Isa) {
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/sim-terrain-resnet18.safetensors");
    let meta = ModelMeta::resolve(&weights, &MetaKeys::default()).unwrap();
    let choice = EngineChoice {
        engine: Engine::Fast,
        isa: IsaChoice::Named(isa.name()),
    };
    let mut model = TerrainModel::load_on(&weights, meta, &Device::Cpu, choice).unwrap();
    assert_eq!(model.engine(), Engine::Fast);
    assert_eq!(model.isa(), Some(isa));
    let (w, h) = (96u32, 96u32);
    let frame = |k: u32| Frame {
        t_ns: u64::from(k),
        width: w,
        height: h,
        format: PixelFormat::Rgb8,
        data: (0..w * h * 3)
            .map(|i| ((i * 7 + k * 13) % 251) as u8)
            .collect(),
        truth: None,
        truth_changes: None,
    };
    let frames: Vec<Frame> = (0..50).map(frame).collect();
    for f in &frames[..5] {
        model.classify(f).unwrap();
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut answers = [0u32; 3];
    for f in &frames[5..] {
        let c = model.classify(f).unwrap();
        answers[c.terrain.index()] += 1;
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(answers.iter().sum::<u32>(), 45);
    assert_eq!(
        allocations,
        0,
        "45 warm frames on {} made {allocations} allocations",
        isa.name()
    );

    // Winograd split by blocks of output channels, which this narrow
    // network's layers do not take (it runs on the full-width stages 3
    // and 4): warm, it allocates nothing either.
    use exohal_candle::fast::activation;
    use exohal_candle::fast::winograd::WinogradConv;
    use exohal_candle::workers::Workers;
    let workers = Workers::per_core();
    let (c, side) = (128usize, 14usize);
    let weight: Vec<f32> = (0..c * c * 9).map(|i| (i % 17) as f32 * 0.01).collect();
    let wino = WinogradConv::new(&weight, &vec![0.1; c], (c, c), isa)
        .unwrap()
        .for_workers(&workers);
    let x = activation(side, side, c, 1, |y, x, ch| ((y + x + ch) % 7) as f32);
    let mut out = activation(side, side, c, 1, |_, _, _| 0.0);
    for _ in 0..2 {
        wino.run_by_blocks(&workers, &x, &mut out, None, true);
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..10 {
        wino.run_by_blocks(&workers, &x, &mut out, None, true);
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(
        allocations,
        0,
        "10 warm Winograd runs by blocks on {} made {allocations} allocations",
        isa.name()
    );
}
