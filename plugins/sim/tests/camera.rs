//! The simulated camera: frames on a fixed grid, tagged with the terrain in
//! view, rendered only when asked.

use exohal_core::{Camera, Terrain};
use exohal_sim::render::{CameraGeometry, Scene};
use exohal_sim::{Path, Renderer, SimCamera, SimWorld, WalkerConfig};

#[test]
fn frames_come_at_the_frame_rate_with_the_truth_and_pixels_when_rendering() {
    let world = SimWorld::new(Path::paper_protocol(), WalkerConfig::default(), 1);
    let scene = Scene::new(world.lock().unwrap().path(), 1);
    let mut plain = SimCamera::new(world.clone(), 30.0, 0.3, 1.4).unwrap();
    let mut rendering = SimCamera::new(world.clone(), 30.0, 0.3, 1.4)
        .unwrap()
        .with_renderer(Renderer {
            scene,
            geometry: CameraGeometry::default(),
            width: 64,
            height: 48,
        });
    let (mut frames, mut stairs_seen) = (0, false);
    for k in 0..3000u64 {
        world.lock().unwrap().advance_to(k * 10_000_000);
        if let Some(f) = plain.read().unwrap() {
            frames += 1;
            assert_eq!((f.width, f.height, f.data.len()), (0, 0, 0));
            stairs_seen |= f.truth == Some(Terrain::InclineStairs);
        }
        if k % 100 == 0 {
            if let Some(f) = rendering.read().unwrap() {
                assert_eq!((f.width, f.height, f.data.len()), (64, 48, 64 * 48 * 3));
                assert!(f.truth.is_some());
            }
        }
    }
    // 30 s at 30 fps, sampled every 10 ms: one frame per 33.3 ms grid slot.
    assert!((895..=905).contains(&frames), "{frames} frames");
    assert!(stairs_seen, "the first flight is within 30 s");
}
