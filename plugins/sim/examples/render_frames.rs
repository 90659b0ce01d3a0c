//! Renders a few camera frames of the paper's path to PPM files, to look at:
//! `cargo run --release -p exohal-sim --example render_frames -- OUT_DIR`.

use exohal_sim::Path;
use exohal_sim::render::{CameraGeometry, Scene};
use std::io::Write;

fn main() -> std::io::Result<()> {
    let dir = std::env::args().nth(1).unwrap_or_else(|| ".".into());
    let path = Path::paper_protocol();
    let scene = Scene::new(&path, 3);
    let mut rgb = Vec::new();
    for (name, at) in [
        ("level", 5.0),
        ("before-stairs", 14.8),
        ("stairs-up", 18.0),
        ("landing", path.segment_start_m(2) + 0.2),
        ("top", 60.0),
        ("stairs-down", path.segment_start_m(17) + 1.0),
    ] {
        let t = std::time::Instant::now();
        scene.render(at, &CameraGeometry::default(), 400, 400, 0, &mut rgb);
        eprintln!("{name}: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
        let mut f = std::fs::File::create(format!("{dir}/{name}.ppm"))?;
        write!(f, "P6\n400 400\n255\n")?;
        f.write_all(&rgb)?;
    }
    Ok(())
}
