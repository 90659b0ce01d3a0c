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
        if k % 100 == 0
            && let Some(f) = rendering.read().unwrap()
        {
            assert_eq!((f.width, f.height, f.data.len()), (64, 48, 64 * 48 * 3));
            assert!(f.truth.is_some());
        }
    }
    // 30 s at 30 fps, sampled every 10 ms: one frame per 33.3 ms grid slot.
    assert!((895..=905).contains(&frames), "{frames} frames");
    assert!(stairs_seen, "the first flight is within 30 s");
}

/// Each frame says when its truth last changed and when it will next, as
/// the walker's own future foretells: the stub classifier errs around
/// changes from it. Over the whole protocol, every change is foreseen (at
/// a time between the two frames whose truth differs, from half a second
/// ahead) and remembered with one index from first sight to last.
#[test]
fn frames_foresee_and_remember_the_changes_of_their_truth() {
    let world = SimWorld::new(Path::paper_protocol(), WalkerConfig::default(), 2);
    let mut camera = SimCamera::new(world.clone(), 30.0, 0.55, 1.4).unwrap();
    let mut frames = Vec::new();
    for k in 0..40_000u64 {
        world.lock().unwrap().advance_to(k * 10_000_000);
        if let Some(f) = camera.read().unwrap() {
            frames.push(f);
        }
    }
    let mut changes = 0;
    for pair in frames.windows(2) {
        let (before, after) = (&pair[0], &pair[1]);
        let (b, a) = (
            before.truth_changes.expect("sim frames are annotated"),
            after.truth_changes.expect("sim frames are annotated"),
        );
        if before.truth == after.truth {
            assert_eq!(b.previous.map(|p| p.index), a.previous.map(|p| p.index));
            continue;
        }
        changes += 1;
        let last = a.previous.expect("a change just happened");
        assert_eq!(
            (Some(last.from), Some(last.to)),
            (before.truth, after.truth)
        );
        assert_eq!(last.index as usize, changes - 1);
        assert!(
            before.t_ns <= last.t_ns && last.t_ns <= after.t_ns,
            "{last:?}"
        );
        // Half a second before, it was foreseen: the same change, at the
        // same time, which the frames bracket.
        let earlier = frames
            .iter()
            .rev()
            .find(|f| f.t_ns + 500_000_000 <= after.t_ns)
            .and_then(|f| f.truth_changes)
            .and_then(|c| c.next)
            .expect("foreseen half a second ahead");
        assert_eq!(earlier, last, "foreseen, then seen");
    }
    assert_eq!(changes, 32, "16 flights come into view and leave it");
}
