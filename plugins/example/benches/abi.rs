//! What the C ABI costs per call: the example plugin's classifier on a
//! 400x400 RGB frame called directly (linked in) and through the library
//! exohal loads (`libexohal_example.so`, through the host's wrappers: the
//! frame view, the plugin's copy of the pixels into a `Frame`, the status
//! and error buffer), and the example IMU's `read` through the library, as
//! the control loop calls it every tick.
//!
//!     cargo bench -p exohal-example-plugin --bench abi

use criterion::{Criterion, criterion_group, criterion_main};
use exohal_core::{Frame, Leg, PixelFormat};
use exohal_example::ExamplePlugin;
use exohal_hal::{BodyMotion, BuildContext, DeviceKind, Plugin as _, RunClock, SharedResources};
use exohal_plugin::{Context, ParamValue, Params, Plugin};
use std::hint::black_box;
use std::path::PathBuf;
use std::sync::Arc;

fn library() -> PathBuf {
    exohal_hal::plugin::dynamic::built_beside_this_executable("exohal_example")
        .expect("libexohal_example.so is built with this bench")
}

fn frame() -> Frame {
    let (w, h) = (400usize, 400usize);
    let data = (0..w * h)
        .flat_map(|i| {
            let v = if (i / w / 25) % 2 == 0 { 200u8 } else { 60 };
            [v, v, v]
        })
        .collect();
    Frame {
        t_ns: 1,
        width: w as u32,
        height: h as u32,
        format: PixelFormat::Rgb8,
        data,
        truth: None,
        truth_changes: None,
    }
}

struct Walking;
impl BodyMotion for Walking {
    fn hip(&self, leg: Leg) -> (f64, f64) {
        (0.3 * leg.index() as f64, 1.0)
    }
    fn t_ns(&self) -> Option<u64> {
        None
    }
}

fn ctx(section: &str, leg: Option<Leg>) -> BuildContext {
    BuildContext {
        section: section.into(),
        leg,
        seed: 1,
        world: None,
        pixels_needed: true,
        clock: RunClock::new(),
        body: Some(Arc::new(Walking)),
        shared: SharedResources::default(),
        faults: Vec::new(),
    }
}

fn bench(c: &mut Criterion) {
    let frame = frame();
    let params = Params::new(
        "classifier",
        vec![
            ("edge_threshold".into(), ParamValue::Float(6.0)),
            ("min_edges".into(), ParamValue::Int(4)),
            ("panic_after_frames".into(), ParamValue::Int(-1)),
        ],
    );
    let mut direct =
        ExamplePlugin::classifier(&params, &Context::standalone("classifier", None, 1)).unwrap();
    c.bench_function("classify 400x400, linked in", |b| {
        b.iter(|| direct.classify(black_box(&frame)).unwrap())
    });

    let registry = exohal_hal::Registry::new();
    let (_, plugin) = registry.load_library(&library()).unwrap();
    let mut loaded = plugin
        .classifier(&toml::Table::new(), &ctx("classifier", None))
        .unwrap();
    c.bench_function("classify 400x400, through the C ABI", |b| {
        b.iter(|| loaded.classify(black_box(&frame)).unwrap())
    });

    let mut imu = plugin
        .imu(&toml::Table::new(), &ctx("imu.left", Some(Leg::Left)))
        .unwrap();
    imu.start().unwrap();
    assert!(plugin.info().kinds.contains(&DeviceKind::Imu));
    // The host's clock advances between calls, so each read is a sample.
    c.bench_function("imu read, through the C ABI", |b| {
        b.iter(|| black_box(imu.read().unwrap()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
