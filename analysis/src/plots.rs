//! The plots of `exohal eval --plots DIR`, as PNG: the terrain timeline
//! against the truth, phase and reference per leg, the confusion matrix and
//! SPARC per segment. Text is drawn with a font compiled into the binary
//! (DejaVu Sans Mono, `analysis/assets/fonts/`), so the plots render on a machine
//! with no fonts installed.

use crate::eval::{Change, Evaluation, Series};
use exohal_core::Terrain;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSansMono.ttf");
const FAMILY: &str = "exohal-mono";

/// Why the plots were not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The font compiled into the binary does not load.
    #[error("the embedded font does not load")]
    Font,
    /// The folder could not be created.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// The system's reason.
        #[source]
        source: std::io::Error,
    },
    /// A plot could not be drawn or written.
    #[error("{}: {why}", .path.display())]
    Draw {
        /// The plot's file.
        path: PathBuf,
        /// plotters' reason.
        why: DrawError,
    },
}

/// plotters' error for one plot, whatever its backend's error type.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct DrawError(String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self(e.to_string())
    }
}

fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    ok.then_some(()).ok_or(PlotError::Font)
}

fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().into()
}

/// y of a class on the timeline: DS 0, LG 1, IS 2.
fn level(t: Terrain) -> f64 {
    match t {
        Terrain::DeclineStairs => 0.0,
        Terrain::LevelGround => 1.0,
        Terrain::InclineStairs => 2.0,
    }
}

fn drawing_error(path: &Path) -> impl Fn(DrawError) -> PlotError + '_ {
    move |why| PlotError::Draw {
        path: path.to_path_buf(),
        why,
    }
}

/// Writes the four plots into `dir` (created if needed); returns their paths.
pub fn write_plots(
    dir: &Path,
    evaluation: &Evaluation,
    series: &Series,
) -> Result<Vec<PathBuf>, PlotError> {
    register_font()?;
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let paths = [
        dir.join("terrain.png"),
        dir.join("phase.png"),
        dir.join("confusion.png"),
        dir.join("sparc.png"),
    ];
    timeline(&paths[0], series).map_err(drawing_error(&paths[0]))?;
    phase(&paths[1], series).map_err(drawing_error(&paths[1]))?;
    confusion(&paths[2], evaluation).map_err(drawing_error(&paths[2]))?;
    sparc_bars(&paths[3], series).map_err(drawing_error(&paths[3]))?;
    Ok(paths.to_vec())
}

fn timeline(path: &Path, series: &Series) -> Result<(), DrawError> {
    let root = BitMapBackend::new(path, (1600, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let end = series.end_s.max(1.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Terrain: gain in force (left leg) against the truth",
            font(24),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..end, -0.5..2.5)?;
    chart
        .configure_mesh()
        .x_desc("time, s")
        .y_labels(3)
        .y_label_formatter(&|y: &f64| match y.round() as i64 {
            0 => "DS".into(),
            1 => "LG".into(),
            2 => "IS".into(),
            _ => String::new(),
        })
        .label_style(font(16))
        .draw()?;
    // Each class held from one change to the next: a step at every change.
    let steps = |level_at: &dyn Fn(&Change) -> Option<f64>| {
        let mut points = Vec::new();
        let mut held: Option<f64> = None;
        for change in &series.timeline {
            let now = level_at(change);
            if let (Some(before), Some(_)) = (held, now) {
                points.push((change.t_s, before));
            }
            if let Some(y) = now {
                points.push((change.t_s, y));
            }
            held = now.or(held);
        }
        if let Some(y) = held {
            points.push((series.end_s, y));
        }
        points
    };
    let truth = steps(&|c| c.truth.map(|t| level(t) + 0.06));
    chart
        .draw_series(LineSeries::new(truth, BLACK.stroke_width(2)))?
        .label("truth under the leg")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    let gain = steps(&|c| Some(level(c.gain_class) - 0.06));
    chart
        .draw_series(LineSeries::new(gain, RED.stroke_width(2)))?
        .label("gain in force")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .label_font(font(16))
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(root.present()?)
}

fn phase(path: &Path, series: &Series) -> Result<(), DrawError> {
    let root = BitMapBackend::new(path, (1600, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let window = &series.window;
    if window.len() < 2 {
        return Ok(root.present()?);
    }
    let (t0, t1) = (window[0].t_s, window[window.len() - 1].t_s);
    for (leg, area) in root.split_evenly((2, 1)).iter().enumerate() {
        let name = ["left", "right"][leg];
        let amplitude = window
            .iter()
            .fold(0.05f64, |m, w| m.max(w.theta_ref[leg].abs()))
            .max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{name} leg: phase φ (rad, left axis) and θref (rad, right axis)"),
                font(22),
            )
            .margin(15)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .right_y_label_area_size(70)
            .build_cartesian_2d(t0..t1, 0.0..std::f64::consts::TAU)?
            .set_secondary_coord(t0..t1, -1.1 * amplitude..1.1 * amplitude);
        chart
            .configure_mesh()
            .x_desc("time, s")
            .label_style(font(15))
            .draw()?;
        chart
            .configure_secondary_axes()
            .label_style(font(15))
            .draw()?;
        chart.draw_series(LineSeries::new(
            window.iter().map(|w| (w.t_s, w.phase[leg])),
            BLUE,
        ))?;
        chart.draw_secondary_series(LineSeries::new(
            window.iter().map(|w| (w.t_s, w.theta_ref[leg])),
            RED.stroke_width(2),
        ))?;
    }
    Ok(root.present()?)
}

fn confusion(path: &Path, evaluation: &Evaluation) -> Result<(), DrawError> {
    let root = BitMapBackend::new(path, (700, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Per-step decisions: rows truth, columns decided", font(20))
        .margin(20)
        .margin_left(70)
        .margin_bottom(50)
        .build_cartesian_2d(0.0..3.0, 0.0..3.0)?;
    let names = ["IS", "LG", "DS"];
    let m = &evaluation.decisions.confusion;
    for truth in 0..3 {
        let row_total: u64 = m[truth].iter().sum::<u64>().max(1);
        for decided in 0..3 {
            let share = m[truth][decided] as f64 / row_total as f64;
            let (x, y) = (decided as f64, 2.0 - truth as f64);
            let shade = RGBColor(
                (255.0 * (1.0 - 0.8 * share)) as u8,
                (255.0 * (1.0 - 0.6 * share)) as u8,
                255,
            );
            chart.draw_series([
                Rectangle::new([(x, y), (x + 1.0, y + 1.0)], shade.filled()),
                Rectangle::new([(x, y), (x + 1.0, y + 1.0)], BLACK.stroke_width(1)),
            ])?;
            chart.draw_series([Text::new(
                format!("{} ({:.0} %)", m[truth][decided], 100.0 * share),
                (x + 0.2, y + 0.55),
                font(20),
            )])?;
        }
    }
    // Class names beside the rows and under the columns.
    for (k, name) in names.iter().enumerate() {
        let (col_x, col_y) = chart.backend_coord(&(k as f64 + 0.45, 0.0));
        let (row_x, row_y) = chart.backend_coord(&(0.0, 2.55 - k as f64));
        root.draw(&Text::new(name.to_string(), (col_x, col_y + 8), font(20)))?;
        root.draw(&Text::new(name.to_string(), (row_x - 40, row_y), font(20)))?;
    }
    let (x, y) = chart.backend_coord(&(1.3, 0.0));
    root.draw(&Text::new("decided", (x, y + 32), font(18)))?;
    let (x, y) = chart.backend_coord(&(0.0, 3.0));
    root.draw(&Text::new("truth", (x - 60, y - 22), font(18)))?;
    Ok(root.present()?)
}

fn sparc_bars(path: &Path, series: &Series) -> Result<(), DrawError> {
    let root = BitMapBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let lowest = series
        .stride_sparc
        .iter()
        .flatten()
        .fold(-1.0f64, |m, v| m.min(*v));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "SPARC of |hip angular velocity| per stride, by segment",
            font(20),
        )
        .margin(20)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..3.0, (1.1 * lowest)..0.0)?;
    chart
        .configure_mesh()
        .x_labels(0)
        .y_desc("SPARC")
        .label_style(font(16))
        .draw()?;
    for (k, terrain) in Terrain::ALL.iter().enumerate() {
        let values = &series.stride_sparc[terrain.index()];
        let x = k as f64;
        if let Some(mean) =
            (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
        {
            chart.draw_series([Rectangle::new(
                [(x + 0.2, mean), (x + 0.8, 0.0)],
                BLUE.mix(0.4).filled(),
            )])?;
        }
        chart.draw_series(values.iter().enumerate().map(|(i, v)| {
            let jitter = 0.3 * ((i * 37 % 100) as f64 / 100.0 - 0.5);
            Circle::new((x + 0.5 + jitter, *v), 2, BLACK.filled())
        }))?;
        chart.draw_series([Text::new(
            format!("{} ({} strides)", terrain.abbreviation(), values.len()),
            (x + 0.25, 0.03 * lowest),
            font(16),
        )])?;
    }
    Ok(root.present()?)
}
