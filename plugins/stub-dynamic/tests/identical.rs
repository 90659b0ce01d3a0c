//! The stub classifier loaded from `libexohal_stub_dynamic.so` answers
//! exactly as the built-in one: frame by frame for the same seed and
//! frames, and over a whole simulated run.

use exohal::builtin::registry;
use exohal_core::{Frame, PixelFormat, Terrain};
use exohal_hal::{BuildContext, DeviceKind, Plugin, RunClock, SharedResources};
use exohal_hal::{Operator, Pacing, run_session};
use std::path::PathBuf;

/// The library cargo built for this test (this crate's cdylib).
fn library() -> PathBuf {
    exohal_hal::plugin::dynamic::built_beside_this_executable("exohal_stub_dynamic")
        .expect("libexohal_stub_dynamic.so is built with this test")
}

fn ctx(seed: u64) -> BuildContext {
    BuildContext {
        section: "classifier".into(),
        leg: None,
        seed,
        world: None,
        pixels_needed: false,
        clock: RunClock::new(),
        body: None,
        shared: SharedResources::default(),
        faults: Vec::new(),
    }
}

fn frames() -> Vec<Frame> {
    (0..3000u64)
        .map(|k| Frame {
            t_ns: k * 33_333_333,
            width: 0,
            height: 0,
            format: PixelFormat::Rgb8,
            data: Vec::new(),
            truth: Terrain::from_index((k / 250 % 3) as usize),
            truth_changes: None,
        })
        .collect()
}

#[test]
fn frame_by_frame_the_answers_are_the_built_in_ones() {
    let r = registry();
    let (_, dynamic) = r.load_library(&library()).unwrap();
    assert_eq!(dynamic.manifest().name, "stub");
    assert!(!dynamic.reads_pixels());
    let builtin = r.get("stub").unwrap();
    for (params, seed) in [
        ("", 1u64),
        ("", 2),
        ("seed = 7\nconfidence_spread = 0.2", 1),
        (
            "matrix = [[0.5, 0.5, 0.0], [0.1, 0.8, 0.1], [0.0, 0.3, 0.7]]\nconfidence_wrong = 0.5",
            3,
        ),
    ] {
        let params: toml::Table = params.parse().unwrap();
        builtin.validate(DeviceKind::Classifier, &params).unwrap();
        dynamic.validate(DeviceKind::Classifier, &params).unwrap();
        let mut a = builtin.classifier(&params, &ctx(seed)).unwrap();
        let mut b = dynamic.classifier(&params, &ctx(seed)).unwrap();
        a.start().unwrap();
        b.start().unwrap();
        let mut wrong = 0;
        for f in frames() {
            let (x, y) = (a.classify(&f).unwrap(), b.classify(&f).unwrap());
            assert_eq!(x, y, "{params:?} seed {seed}, frame at {} ns", f.t_ns);
            wrong += usize::from(Some(x.terrain) != f.truth);
        }
        assert!(wrong > 100, "the answers are not trivially the truth");
    }
    // A bad matrix is refused by both, naming the row.
    let bad: toml::Table = "matrix = [[0.5, 0.6, 0.0], [0, 1, 0], [0, 0, 1]]"
        .parse()
        .unwrap();
    let e = dynamic.classifier(&bad, &ctx(1)).err().unwrap();
    assert!(e.message.contains("matrix row 0 (IS)"), "{e}");
}

#[test]
fn a_whole_simulated_run_is_the_same_either_way() {
    let r = registry();
    let run = |sets: &[String]| {
        let profile = r.load_profile("sim", sets, None).unwrap();
        let mut summary =
            run_session(&profile, &r, Pacing::Virtual, &Operator::new(), &mut |_| {}).unwrap();
        summary.wall = Default::default();
        summary.profile.clear();
        summary
    };
    let sets = |more: &[&str]| -> Vec<String> {
        let mut v = vec!["run.duration_s=120".to_string()];
        v.extend(more.iter().map(|s| s.to_string()));
        v
    };
    let path = format!("classifier.plugin.path={}", library().display());
    // The library is the independent model (its frames carry no
    // `truth_changes`); the sim profile's own classifier section, which the
    // library swapped in clears, names the correlated one.
    let builtin = run(&sets(&["classifier.model=independent"]));
    let dynamic = run(&sets(&[&path]));
    assert!(builtin.decisions.steps["left"] > 50);
    assert_eq!(builtin, dynamic);
    // The seed matters, so the equality above is not a coincidence.
    let reseeded = run(&sets(&[&path, "run.seed=2"]));
    assert_ne!(builtin.decisions.confusion, reseeded.decisions.confusion);
}
