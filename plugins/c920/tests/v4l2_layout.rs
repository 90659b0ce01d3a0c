//! The pre-generated V4L2 bindings (vendor/v4l2-sys-mit) against the
//! kernel headers installed here: a C program compiled with the system's
//! `cc` prints every struct's size, the offsets of the fields the camera
//! driver and the `v4l` crate read, and every ioctl number `v4l` defines;
//! the same figures from the Rust side must match, one by one. No bindgen
//! or libclang: only the C compiler and `<linux/videodev2.h>`.
//!
//! Where the headers or the compiler are missing the test says SKIPPED and
//! why; `EXOHAL_REQUIRE_KERNEL_HEADERS=1` (CI) turns that into a failure.

use std::mem::{offset_of, size_of};
use std::path::Path;
use std::process::Command;
use v4l::v4l_sys::*;
use v4l::v4l2::vidioc;

/// One figure: its label (the C expression's name) and its value in Rust.
struct Figure {
    label: String,
    c_expr: String,
    rust: u64,
}

macro_rules! sizes {
    ($figures:ident; $($ty:ident),* $(,)?) => {
        $(
            $figures.push(Figure {
                label: format!("sizeof {}", stringify!($ty)),
                c_expr: format!("sizeof(struct {})", stringify!($ty)),
                rust: size_of::<$ty>() as u64,
            });
        )*
    };
}

macro_rules! offsets {
    ($figures:ident; $ty:ident { $($rust:tt => $c:ident),* $(,)? }) => {
        $(
            $figures.push(Figure {
                label: format!("offsetof {}.{}", stringify!($ty), stringify!($c)),
                c_expr: format!("offsetof(struct {}, {})", stringify!($ty), stringify!($c)),
                rust: offset_of!($ty, $rust) as u64,
            });
        )*
    };
}

macro_rules! ioctls {
    ($figures:ident; $($name:ident),* $(,)?) => {
        $(
            $figures.push(Figure {
                label: stringify!($name).to_string(),
                c_expr: format!("(unsigned long long)(unsigned long){}", stringify!($name)),
                rust: vidioc::$name as u64,
            });
        )*
    };
}

fn figures() -> Vec<Figure> {
    let mut f = Vec::new();
    sizes!(f;
        v4l2_capability, v4l2_format, v4l2_pix_format, v4l2_pix_format_mplane,
        v4l2_requestbuffers, v4l2_buffer, v4l2_plane, v4l2_exportbuffer,
        v4l2_fmtdesc, v4l2_frmsizeenum, v4l2_frmsize_discrete,
        v4l2_frmsize_stepwise, v4l2_frmivalenum, v4l2_frmival_stepwise,
        v4l2_fract, v4l2_streamparm, v4l2_captureparm, v4l2_outputparm,
        v4l2_control, v4l2_queryctrl, v4l2_query_ext_ctrl, v4l2_querymenu,
        v4l2_ext_controls, v4l2_ext_control, v4l2_timecode, v4l2_input,
        v4l2_output, v4l2_standard, v4l2_tuner, v4l2_modulator, v4l2_audio,
        v4l2_audioout, v4l2_frequency, v4l2_cropcap, v4l2_crop, v4l2_edid,
        v4l2_enc_idx, v4l2_encoder_cmd, v4l2_framebuffer,
        v4l2_jpegcompression, v4l2_sliced_vbi_cap, v4l2_rect, v4l2_event,
        timeval,
    );
    offsets!(f; v4l2_capability {
        driver => driver, card => card, bus_info => bus_info, version => version,
        capabilities => capabilities, device_caps => device_caps, reserved => reserved,
    });
    offsets!(f; v4l2_format { type_ => type, fmt => fmt });
    offsets!(f; v4l2_pix_format {
        width => width, height => height, pixelformat => pixelformat, field => field,
        bytesperline => bytesperline, sizeimage => sizeimage, colorspace => colorspace,
        priv_ => priv, flags => flags, __bindgen_anon_1 => ycbcr_enc,
        quantization => quantization, xfer_func => xfer_func,
    });
    offsets!(f; v4l2_requestbuffers {
        count => count, type_ => type, memory => memory, capabilities => capabilities,
        flags => flags, reserved => reserved,
    });
    offsets!(f; v4l2_buffer {
        index => index, type_ => type, bytesused => bytesused, flags => flags,
        field => field, timestamp => timestamp, timecode => timecode,
        sequence => sequence, memory => memory, m => m, length => length,
        reserved2 => reserved2, __bindgen_anon_1 => request_fd,
    });
    offsets!(f; v4l2_fmtdesc {
        index => index, type_ => type, flags => flags, description => description,
        pixelformat => pixelformat, mbus_code => mbus_code,
    });
    offsets!(f; v4l2_frmsizeenum {
        index => index, pixel_format => pixel_format, type_ => type,
        __bindgen_anon_1 => discrete, reserved => reserved,
    });
    offsets!(f; v4l2_frmivalenum {
        index => index, pixel_format => pixel_format, width => width, height => height,
        type_ => type, __bindgen_anon_1 => discrete, reserved => reserved,
    });
    offsets!(f; v4l2_streamparm { type_ => type, parm => parm });
    offsets!(f; v4l2_captureparm {
        capability => capability, capturemode => capturemode,
        timeperframe => timeperframe, extendedmode => extendedmode,
        readbuffers => readbuffers,
    });
    offsets!(f; v4l2_control { id => id, value => value });
    offsets!(f; v4l2_queryctrl {
        id => id, type_ => type, name => name, minimum => minimum, maximum => maximum,
        step => step, default_value => default_value, flags => flags,
    });
    offsets!(f; v4l2_query_ext_ctrl {
        id => id, type_ => type, name => name, minimum => minimum, maximum => maximum,
        step => step, default_value => default_value, flags => flags,
        elem_size => elem_size, elems => elems, nr_of_dims => nr_of_dims, dims => dims,
    });
    offsets!(f; v4l2_querymenu { id => id, index => index, __bindgen_anon_1 => name });
    offsets!(f; v4l2_ext_controls {
        __bindgen_anon_1 => which, count => count, error_idx => error_idx,
        request_fd => request_fd, controls => controls,
    });
    offsets!(f; v4l2_ext_control {
        id => id, size => size, reserved2 => reserved2, __bindgen_anon_1 => value,
    });
    ioctls!(f;
        VIDIOC_QUERYCAP, VIDIOC_ENUM_FMT, VIDIOC_G_FMT,
        VIDIOC_S_FMT, VIDIOC_REQBUFS, VIDIOC_QUERYBUF, VIDIOC_G_FBUF,
        VIDIOC_S_FBUF, VIDIOC_OVERLAY, VIDIOC_QBUF, VIDIOC_EXPBUF, VIDIOC_DQBUF,
        VIDIOC_STREAMON, VIDIOC_STREAMOFF, VIDIOC_G_PARM, VIDIOC_S_PARM,
        VIDIOC_G_STD, VIDIOC_S_STD, VIDIOC_ENUMSTD, VIDIOC_ENUMINPUT,
        VIDIOC_G_CTRL, VIDIOC_S_CTRL, VIDIOC_G_TUNER, VIDIOC_S_TUNER,
        VIDIOC_G_AUDIO, VIDIOC_S_AUDIO, VIDIOC_QUERYCTRL, VIDIOC_QUERYMENU,
        VIDIOC_G_INPUT, VIDIOC_S_INPUT, VIDIOC_G_EDID, VIDIOC_S_EDID,
        VIDIOC_G_OUTPUT, VIDIOC_S_OUTPUT, VIDIOC_ENUMOUTPUT, VIDIOC_G_AUDOUT,
        VIDIOC_S_AUDOUT, VIDIOC_G_MODULATOR, VIDIOC_S_MODULATOR,
        VIDIOC_G_FREQUENCY, VIDIOC_S_FREQUENCY, VIDIOC_CROPCAP, VIDIOC_G_CROP,
        VIDIOC_S_CROP, VIDIOC_G_JPEGCOMP, VIDIOC_S_JPEGCOMP, VIDIOC_QUERYSTD,
        VIDIOC_TRY_FMT, VIDIOC_ENUMAUDIO, VIDIOC_ENUMAUDOUT, VIDIOC_G_PRIORITY,
        VIDIOC_S_PRIORITY, VIDIOC_G_SLICED_VBI_CAP, VIDIOC_LOG_STATUS,
        VIDIOC_G_EXT_CTRLS, VIDIOC_S_EXT_CTRLS, VIDIOC_TRY_EXT_CTRLS,
        VIDIOC_ENUM_FRAMESIZES, VIDIOC_ENUM_FRAMEINTERVALS, VIDIOC_G_ENC_INDEX,
        VIDIOC_ENCODER_CMD, VIDIOC_TRY_ENCODER_CMD, VIDIOC_QUERY_EXT_CTRL,
    );
    // Constants the driver passes as they are.
    for (label, rust) in [
        (
            "V4L2_BUF_TYPE_VIDEO_CAPTURE",
            u64::from(v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE),
        ),
        ("V4L2_MEMORY_MMAP", u64::from(v4l2_memory_V4L2_MEMORY_MMAP)),
        ("V4L2_CAP_VIDEO_CAPTURE", u64::from(V4L2_CAP_VIDEO_CAPTURE)),
        ("V4L2_CAP_STREAMING", u64::from(V4L2_CAP_STREAMING)),
        ("V4L2_CID_EXPOSURE_AUTO", u64::from(V4L2_CID_EXPOSURE_AUTO)),
        ("V4L2_CID_FOCUS_AUTO", u64::from(V4L2_CID_FOCUS_AUTO)),
        (
            "V4L2_CTRL_FLAG_NEXT_CTRL",
            u64::from(V4L2_CTRL_FLAG_NEXT_CTRL),
        ),
    ] {
        f.push(Figure {
            label: label.into(),
            c_expr: format!("(unsigned long long)({label})"),
            rust,
        });
    }
    f
}

/// Why the check cannot run here, if it cannot.
fn missing() -> Option<String> {
    if !Path::new("/usr/include/linux/videodev2.h").is_file() {
        return Some(
            "no /usr/include/linux/videodev2.h (Debian: linux-libc-dev, which libc6-dev brings)"
                .into(),
        );
    }
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    match Command::new(&cc).arg("--version").output() {
        Ok(out) if out.status.success() => None,
        _ => Some(format!("no C compiler ({cc} --version failed)")),
    }
}

#[test]
fn pregenerated_bindings_match_the_installed_kernel_headers() {
    if let Some(why) = missing() {
        let required = std::env::var("EXOHAL_REQUIRE_KERNEL_HEADERS").is_ok_and(|v| v == "1");
        assert!(!required, "EXOHAL_REQUIRE_KERNEL_HEADERS=1 but {why}");
        eprintln!("SKIPPED v4l2 layout check: {why}");
        return;
    }
    // The headers installed are this machine's: they check the bindings of
    // the architecture being built (x86_64 on CI; aarch64 on a Jetson).
    let figures = figures();
    let dir = std::env::temp_dir().join(format!("exohal-v4l2-layout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let source = dir.join("layout.c");
    let mut c = String::from(
        "#include <stddef.h>\n#include <stdio.h>\n#include <linux/videodev2.h>\nint main(void) {\n",
    );
    for figure in &figures {
        c.push_str(&format!(
            "  printf(\"%s=%llu\\n\", \"{}\", (unsigned long long)({}));\n",
            figure.label, figure.c_expr
        ));
    }
    c.push_str("  return 0;\n}\n");
    std::fs::write(&source, c).unwrap();
    let binary = dir.join("layout");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let built = Command::new(&cc)
        .arg(&source)
        .arg("-o")
        .arg(&binary)
        .output()
        .unwrap();
    assert!(
        built.status.success(),
        "{cc} {}: {}",
        source.display(),
        String::from_utf8_lossy(&built.stderr)
    );
    let out = Command::new(&binary).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let from_c: std::collections::HashMap<&str, u64> = text
        .lines()
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (k, v.parse().unwrap()))
        .collect();
    let mut wrong = Vec::new();
    for figure in &figures {
        let c = from_c[figure.label.as_str()];
        if c != figure.rust {
            wrong.push(format!(
                "{}: the headers say {c:#x}, the bindings {:#x}",
                figure.label, figure.rust
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        wrong.is_empty(),
        "{} of {} figures differ (rerun vendor/v4l2-sys-mit/generate.sh):\n{}",
        wrong.len(),
        figures.len(),
        wrong.join("\n")
    );
    eprintln!(
        "{} sizes, offsets and ioctl numbers match <linux/videodev2.h>",
        figures.len()
    );
}
