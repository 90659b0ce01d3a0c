//! What a V4L2 camera offers (formats, discrete sizes, frame rates) and the
//! choice among them, pure: the device driver fills [`Capabilities`] from
//! VIDIOC_ENUM_FMT / ENUM_FRAMESIZES / ENUM_FRAMEINTERVALS, tests from
//! `v4l2-ctl --list-formats-ext` listings ([`Capabilities::parse_listing`]).

use std::fmt;

/// A pixel format's four-character code.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    /// Motion-JPEG.
    pub const MJPG: FourCc = FourCc(*b"MJPG");
    /// Packed YUV 4:2:2.
    pub const YUYV: FourCc = FourCc(*b"YUYV");

    /// The format a profile or the CLI names: `mjpg` (or `mjpeg`) or
    /// `yuyv`, any case; the formats exohal decodes.
    pub fn from_name(name: &str) -> Option<FourCc> {
        match name.to_ascii_lowercase().as_str() {
            "mjpg" | "mjpeg" => Some(FourCc::MJPG),
            "yuyv" => Some(FourCc::YUYV),
            _ => None,
        }
    }
}

impl fmt::Display for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&String::from_utf8_lossy(&self.0))
    }
}

impl fmt::Debug for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "'{self}'")
    }
}

/// One size of one format, with the frame rates it offers.
#[derive(Clone, Debug, PartialEq)]
pub struct Mode {
    /// The format.
    pub fourcc: FourCc,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frame rates, fps, as the driver lists them.
    pub fps: Vec<f64>,
}

/// Everything a camera offers.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Capabilities {
    /// Every (format, size) with its rates.
    pub modes: Vec<Mode>,
}

/// What a profile asks for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Request {
    /// The format.
    pub fourcc: FourCc,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frame rate, fps.
    pub fps: f64,
}

/// What to set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    /// The format.
    pub fourcc: FourCc,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frame rate, fps.
    pub fps: f64,
}

/// Why a listing did not parse, or why no mode fits a request.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CapsError {
    /// A line of a `v4l2-ctl --list-formats-ext` listing that does not
    /// read.
    #[error("line {line}: {why}: {text:?}")]
    Listing {
        /// Its number, from 1.
        line: usize,
        /// What it lacks.
        why: &'static str,
        /// The line, trimmed.
        text: String,
    },
    /// The camera does not offer the format at all.
    #[error("the camera has no {fourcc} format; it offers {}", list(.offered))]
    NoFormat {
        /// The format asked for.
        fourcc: FourCc,
        /// The formats it has.
        offered: Vec<FourCc>,
    },
    /// The format, but no size of it at the rate.
    #[error(
        "the camera offers no {} mode of at least {}x{} at {} fps; it offers {}",
        .want.fourcc, .want.width, .want.height, .want.fps, modes(.offered)
    )]
    NoMode {
        /// What was asked for.
        want: Request,
        /// The format's modes.
        offered: Vec<Mode>,
    },
}

fn list(formats: &[FourCc]) -> String {
    formats
        .iter()
        .map(FourCc::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// `WxH@FPS`, each with its highest rate.
fn modes(modes: &[Mode]) -> String {
    modes
        .iter()
        .map(|m| {
            let top = m.fps.iter().copied().fold(0.0, f64::max);
            format!("{}x{}@{top}", m.width, m.height)
        })
        .collect::<Vec<_>>()
        .join(", ")
}

impl Capabilities {
    /// The formats offered, in the driver's order.
    pub fn formats(&self) -> Vec<FourCc> {
        let mut out: Vec<FourCc> = Vec::new();
        for m in &self.modes {
            if !out.contains(&m.fourcc) {
                out.push(m.fourcc);
            }
        }
        out
    }

    /// Reads a `v4l2-ctl --list-formats-ext` listing (discrete sizes and
    /// intervals, as UVC webcams report them).
    pub fn parse_listing(text: &str) -> Result<Capabilities, CapsError> {
        let mut caps = Capabilities::default();
        let mut fourcc = None;
        for (n, line) in text.lines().enumerate() {
            let line = line.trim();
            let bad = |why: &'static str| CapsError::Listing {
                line: n + 1,
                why,
                text: line.to_string(),
            };
            if line.starts_with('[') {
                let code = line
                    .split('\'')
                    .nth(1)
                    .filter(|c| c.len() == 4)
                    .ok_or_else(|| bad("a format without a 4-character code"))?;
                let mut b = [0u8; 4];
                b.copy_from_slice(code.as_bytes());
                fourcc = Some(FourCc(b));
            } else if let Some(size) = line.strip_prefix("Size: Discrete ") {
                let (w, h) = size
                    .split_once('x')
                    .and_then(|(w, h)| Some((w.trim().parse().ok()?, h.trim().parse().ok()?)))
                    .ok_or_else(|| bad("a size that is not WxH"))?;
                caps.modes.push(Mode {
                    fourcc: fourcc.ok_or_else(|| bad("a size before any format"))?,
                    width: w,
                    height: h,
                    fps: Vec::new(),
                });
            } else if let Some(interval) = line.strip_prefix("Interval: Discrete ") {
                let fps: f64 = interval
                    .split('(')
                    .nth(1)
                    .and_then(|f| f.split_whitespace().next())
                    .and_then(|f| f.parse().ok())
                    .ok_or_else(|| bad("an interval without its fps"))?;
                caps.modes
                    .last_mut()
                    .ok_or_else(|| bad("an interval before any size"))?
                    .fps
                    .push(fps);
            }
        }
        Ok(caps)
    }

    /// The mode to set for `want`: the wanted format at the wanted size if
    /// it offers the rate, else the smallest larger size of that format
    /// that does (the frame is cropped and resized anyway). The rate is the
    /// lowest offered at or above the wanted one. An error lists what the
    /// camera offers.
    pub fn negotiate(&self, want: &Request) -> Result<Choice, CapsError> {
        let rate_for = |m: &Mode| {
            m.fps
                .iter()
                .copied()
                .filter(|&f| f >= want.fps - 0.01)
                .min_by(f64::total_cmp)
        };
        let mut candidates: Vec<(&Mode, f64)> = self
            .modes
            .iter()
            .filter(|m| m.fourcc == want.fourcc && m.width >= want.width && m.height >= want.height)
            .filter_map(|m| rate_for(m).map(|f| (m, f)))
            .collect();
        candidates.sort_by_key(|(m, _)| (m.width as u64 * m.height as u64, m.width));
        if let Some((m, fps)) = candidates.first() {
            return Ok(Choice {
                fourcc: m.fourcc,
                width: m.width,
                height: m.height,
                fps: *fps,
            });
        }
        let formats = self.formats();
        if !formats.contains(&want.fourcc) {
            return Err(CapsError::NoFormat {
                fourcc: want.fourcc,
                offered: formats,
            });
        }
        Err(CapsError::NoMode {
            want: *want,
            offered: self
                .modes
                .iter()
                .filter(|m| m.fourcc == want.fourcc)
                .cloned()
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing(name: &str) -> Capabilities {
        let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
        Capabilities::parse_listing(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    fn want(fourcc: FourCc, width: u32, height: u32, fps: f64) -> Request {
        Request {
            fourcc,
            width,
            height,
            fps,
        }
    }

    #[test]
    fn both_c920_models_give_mjpg_640x480_at_30() {
        for model in ["c920-046d-082d.txt", "c920-046d-0892.txt"] {
            let caps = listing(model);
            let c = caps.negotiate(&want(FourCc::MJPG, 640, 480, 30.0)).unwrap();
            assert_eq!(
                (c.fourcc, c.width, c.height, c.fps),
                (FourCc::MJPG, 640, 480, 30.0)
            );
        }
        let old = listing("c920-046d-082d.txt");
        let new = listing("c920-046d-0892.txt");
        assert!(old.formats().contains(&FourCc(*b"H264")));
        assert!(
            !new.formats().contains(&FourCc(*b"H264")),
            "the 0892 has no H264"
        );
    }

    #[test]
    fn yuyv_at_720p_cannot_do_30_fps_and_says_what_it_can() {
        let caps = listing("c920-046d-0892.txt");
        let c = caps
            .negotiate(&want(FourCc::YUYV, 1280, 720, 10.0))
            .unwrap();
        assert_eq!((c.width, c.height, c.fps), (1280, 720, 10.0));
        let e = caps
            .negotiate(&want(FourCc::YUYV, 1280, 720, 30.0))
            .unwrap_err();
        assert!(
            matches!(&e, CapsError::NoMode { offered, .. } if offered.iter().any(|m| (m.width, m.height) == (1280, 720)))
                && e.to_string().contains("1280x720@10")
                && e.to_string().contains("no YUYV mode"),
            "{e}"
        );
        // At 30 fps YUYV is 640x480 at most... or 800x448, the smallest
        // mode covering 640x400.
        let c = caps.negotiate(&want(FourCc::YUYV, 640, 400, 30.0)).unwrap();
        assert_eq!((c.width, c.height), (640, 480));
    }

    #[test]
    fn another_webcam_rounds_up_to_its_own_sizes_and_missing_formats_are_named() {
        let caps = listing("lifecam-hd3000-045e-0810.txt");
        let c = caps.negotiate(&want(FourCc::MJPG, 400, 400, 30.0)).unwrap();
        assert_eq!(
            (c.width, c.height, c.fps),
            (640, 480, 30.0),
            "the smallest that covers 400x400"
        );
        let c = caps.negotiate(&want(FourCc::MJPG, 640, 480, 20.0)).unwrap();
        assert_eq!(c.fps, 30.0, "the lowest rate at or above the wanted one");
        let e = caps
            .negotiate(&want(FourCc(*b"H264"), 640, 480, 30.0))
            .unwrap_err();
        assert!(
            e.to_string().contains("no H264 format") && e.to_string().contains("YUYV, MJPG"),
            "{e}"
        );
    }

    #[test]
    fn a_listing_that_does_not_parse_names_its_line() {
        let e = Capabilities::parse_listing("\t[0]: 'MJPG'\n\t\tSize: Discrete 640by480\n")
            .unwrap_err();
        assert!(
            matches!(
                &e,
                CapsError::Listing {
                    line: 2,
                    why: "a size that is not WxH",
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().starts_with("line 2"), "{e}");
    }
}
