//! The `exohal` command line. Each subcommand is a thin front over the
//! library; messages go to stderr, data to stdout or the named file.

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use exohal::phase_csv::{PhaseOptions, run_phase};
use exohal_core::gait::{OscillatorConfig, PhaseConfig, PsiMode};
use indicatif::{ProgressBar, ProgressStyle};
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// exohal: the controller of a vision-assisted hip exosuit.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs the gait-phase estimator (adaptive oscillators and ψ) offline on a
    /// recorded hip angle.
    ///
    /// Input: CSV with header `t_s,hip_deg` (seconds, degrees, one leg; other
    /// columns are ignored). Output: CSV with header
    /// `t_s,hip_deg,theta_hat_deg,omega_rad_s,phase1_rad,psi_rad,phase_rad,step_start`.
    /// Rows with a NaN angle, or a time not after the previous row, are
    /// reported on stderr and skipped.
    Phase(PhaseArgs),
    /// Runs the controller on a hardware profile and prints a summary.
    ///
    /// Simulated profiles run in virtual time, as fast as the CPU allows;
    /// the same seed gives the same run, bit for bit.
    Run(RunArgs),
    /// Re-runs a recording (`exohal run --record`).
    ///
    /// `--check` re-runs the controller on the recorded IMU samples, motor
    /// feedback and classifications and confirms that every recorded
    /// decision and command is reproduced bit for bit, or reports the first
    /// divergence (time, channel, field, both values) and exits non-zero.
    Replay(ReplayArgs),
    /// The paper's analysis of a recording: per-step precision with the
    /// confusion matrix, accuracy around transitions, per-frame precision,
    /// per segment steps, cadence, peak swing velocity and SPARC, and with
    /// gas-analyser data the net metabolic power and cost of transport.
    Eval(EvalArgs),
    /// Lists the profiles, or shows one resolved.
    #[command(subcommand)]
    Profiles(ProfilesCommand),
    /// Lists the plugins.
    #[command(subcommand)]
    Plugins(PluginsCommand),
    /// Serves a wire-level emulator of a device on a new pseudo-terminal and
    /// prints its path (`/dev/pts/N`) as the first line, for any client.
    #[command(subcommand)]
    Emulate(EmulateCommand),
    /// Bring-up tools for a Bosch BNO055 on a serial port.
    #[command(subcommand)]
    Bno055(Bno055Command),
    /// Bus tools for the T-Motor AK60-6 on CAN.
    #[command(subcommand)]
    Ak60(Ak60Command),
    /// V4L2 cameras: what is attached, and what one delivers.
    #[command(subcommand)]
    Camera(CameraCommand),
    /// Every image of a folder through a classifier plugin: per-image
    /// predictions and, when the images are labelled (sub-folders IS/, LG/,
    /// DS/ or a CSV index), the confusion matrix and per-class precision.
    /// Images that do not decode are reported by name and the rest go on.
    Classify(ClassifyArgs),
    /// Training data for terrain classifiers.
    #[command(subcommand)]
    Dataset(DatasetCommand),
    /// Trains the candle ResNet-18 terrain classifier on labelled images
    /// (a folder per class, IS/ LG/ DS/ or ExoNet's 12 class names, or a
    /// StairNet/ExoNet-style CSV index) and writes a torchvision
    /// `state_dict` as safetensors with its metadata beside it
    /// (MODEL.toml), ready for `--set classifier.weights=MODEL`.
    ///
    /// Adam on cross-entropy, the learning rate multiplied by
    /// `--lr-gamma` every `--lr-step` epochs, a stratified
    /// train/validation/test split, augmentation (mirror, brightness and
    /// contrast; crops with `--crop`). The epoch with the best validation accuracy is kept;
    /// the test set's confusion matrix and per-class precision are those
    /// of the saved file. A checkpoint after every epoch
    /// (MODEL.checkpoint/) lets `--resume` carry on exactly.
    ///
    /// Presets: `cpu` (the default: width 16, 96x96, 12 epochs, learning
    /// rate 1e-3 divided by ten every 5) and `paper` (the paper's recipe:
    /// a full-width ResNet-18 at 400x400, Adam, batch 16, 60 epochs,
    /// learning rate 0.1 divided by ten every 20, 80/10/10). Any option
    /// below overrides its preset.
    Train(TrainArgs),
}

#[derive(Args)]
struct TrainArgs {
    /// The images: a folder per class, or with --index a CSV.
    #[arg(long)]
    data: PathBuf,
    /// A CSV index of `filename,category` rows (StairNet/ExoNet style).
    #[arg(long)]
    index: Option<PathBuf>,
    /// Where the model goes (MODEL.safetensors; MODEL.toml beside it).
    #[arg(long)]
    out: PathBuf,
    /// cpu or paper.
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Epochs in all.
    #[arg(long)]
    epochs: Option<usize>,
    /// Pictures per batch.
    #[arg(long)]
    batch: Option<usize>,
    /// Starting learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Multiply the learning rate by --lr-gamma every this many epochs.
    #[arg(long)]
    lr_step: Option<usize>,
    /// That factor.
    #[arg(long)]
    lr_gamma: Option<f64>,
    /// Adam's L2 penalty (PyTorch's weight_decay).
    #[arg(long)]
    weight_decay: Option<f64>,
    /// First-stage width of the ResNet-18 (64: torchvision's).
    #[arg(long)]
    width: Option<usize>,
    /// Input side, pixels.
    #[arg(long)]
    input_size: Option<u32>,
    /// train,validation,test fractions per class.
    #[arg(long)]
    split: Option<String>,
    /// Seed of the split, initial weights, order and augmentation.
    #[arg(long)]
    seed: Option<u64>,
    /// Train on the pictures as they are.
    #[arg(long)]
    no_augment: bool,
    /// Also crop a random square of at least this fraction of the side and
    /// scale it back (1: no crop, the default; labels that depend on what
    /// is at a picture's edges, as the terrain ahead does, suffer crops).
    #[arg(long)]
    crop: Option<f64>,
    /// The checkpoint folder (default MODEL.checkpoint beside MODEL).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Carry on from the checkpoint.
    #[arg(long)]
    resume: bool,
    /// Start from these weights (MODEL.safetensors of the same width, e.g.
    /// a model trained before) instead of a seeded draw: fine-tuning.
    #[arg(long, value_name = "MODEL.safetensors", conflicts_with = "resume")]
    init: Option<PathBuf>,
    /// Also write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn train(args: &TrainArgs) -> Result<()> {
    use exohal_candle::train::{Augment, Split, TrainConfig};
    let mut config = match args.preset.as_str() {
        "cpu" => TrainConfig::cpu(),
        "paper" => TrainConfig::paper(),
        other => anyhow::bail!("--preset {other:?}: expected cpu or paper"),
    };
    if let Some(v) = args.epochs {
        config.epochs = v;
    }
    if let Some(v) = args.batch {
        config.batch = v;
    }
    if let Some(v) = args.lr {
        config.adam.lr = v;
    }
    if let Some(v) = args.lr_step {
        config.lr_step_epochs = v;
    }
    if let Some(v) = args.lr_gamma {
        config.lr_gamma = v;
    }
    if let Some(v) = args.weight_decay {
        config.adam.weight_decay = v;
    }
    if let Some(v) = args.width {
        config.width = v;
    }
    if let Some(v) = args.input_size {
        config.input_size = v;
    }
    if let Some(v) = &args.split {
        config.split = Split::parse(v).map_err(anyhow::Error::msg)?;
    }
    if let Some(v) = args.seed {
        config.seed = v;
    }
    if let Some(crop) = args.crop {
        if !(0.3..=1.0).contains(&crop) {
            anyhow::bail!("--crop: expected a fraction from 0.3 to 1, got {crop}");
        }
        config.augment.min_crop = crop;
    }
    if args.no_augment {
        config.augment = Augment::NONE;
    }
    config.init = args.init.clone();
    let checkpoint = args
        .checkpoint
        .clone()
        .unwrap_or_else(|| exohal_candle::train::default_checkpoint_dir(&args.out));
    let report = exohal::train_cli::train(
        &args.data,
        args.index.as_deref(),
        &args.out,
        &checkpoint,
        args.resume,
        &config,
    )
    .map_err(anyhow::Error::msg)?;
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, text + "\n").with_context(|| path.display().to_string())?;
    }
    Ok(())
}

#[derive(Subcommand)]
enum CameraCommand {
    /// Lists the V4L2 capture devices with their formats, sizes and rates.
    List {
        /// One JSON document instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Opens a camera, negotiates a mode, streams and reports the format
    /// set and the frame rate measured.
    Probe {
        /// The device (`/dev/video0`, `/dev/v4l/by-id/...`).
        device: String,
        /// mjpg or yuyv.
        #[arg(long, default_value = "mjpg")]
        format: String,
        /// Capture width asked for.
        #[arg(long, default_value_t = 640)]
        width: u32,
        /// Capture height asked for.
        #[arg(long, default_value_t = 480)]
        height: u32,
        /// Frame rate asked for.
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        /// How long to stream, s.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// One JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum DatasetCommand {
    /// Renders labelled pictures with the sim camera's renderer into a
    /// folder per class (OUT/IS, OUT/LG, OUT/DS): stair geometry, camera
    /// height, pitch and field of view, walkway, textures, lighting,
    /// exposure, blur and noise vary; the classes share textures, palettes
    /// and lighting, so only geometry tells them apart.
    Synth {
        /// A new (or empty) folder.
        #[arg(long)]
        out: PathBuf,
        /// Pictures per class.
        #[arg(long)]
        per_class: u64,
        /// Seed of every picture.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Picture size, pixels (square).
        #[arg(long, default_value_t = 400)]
        size: u32,
    },
}

fn dataset(command: &DatasetCommand) -> Result<()> {
    let DatasetCommand::Synth {
        out,
        per_class,
        seed,
        size,
    } = command;
    if !(16..=2048).contains(size) {
        anyhow::bail!("--size: expected 16 to 2048 pixels, got {size}");
    }
    let config = exohal_sim::synth::SynthConfig {
        size: *size,
        seed: *seed,
        ..Default::default()
    };
    let bar = indicatif::ProgressBar::new(per_class * 3);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    exohal::dataset::synth(out, *per_class, &config, threads, &|| bar.inc(1))
        .map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    println!(
        "{}: {per_class} pictures of each of IS, LG, DS, {size}x{size}, seed {seed}",
        out.display()
    );
    Ok(())
}

#[derive(Args)]
struct ClassifyArgs {
    /// The classifier plugin (`exohal plugins list` names them).
    #[arg(long)]
    classifier: String,
    /// A parameter of the classifier, KEY=VALUE (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
    /// The folder of JPEG or PNG images.
    #[arg(long)]
    images: PathBuf,
    /// A CSV index of `filename,category` rows labelling the images.
    #[arg(long)]
    index: Option<PathBuf>,
    /// The classifier's input size, pixels (images are centre-cropped to
    /// its aspect and resized).
    #[arg(long, default_value_t = 400)]
    size: u32,
    /// One JSON document: images, errors, timing, confusion, precision.
    #[arg(long)]
    json: bool,
}

#[derive(Subcommand)]
enum Ak60Command {
    /// Decodes a candump log (`candump -L` lines: `(timestamp) iface
    /// ID#DATA`): one JSON object per frame on stdout, one a line, fields in
    /// output-side SI units; lines and frames it does not understand go to
    /// stderr with their line numbers.
    Decode {
        /// The log (`-` for standard input).
        file: PathBuf,
        /// Read the firmware variant (mode, position side, temperature
        /// byte, MIT ranges) from this profile's ak60 motor section; the
        /// flags below override it.
        #[arg(long)]
        profile: Option<String>,
        /// With --profile: the motor section, left or right.
        #[arg(long, default_value = "left", value_parser = parse_leg)]
        motor: exohal_core::Leg,
        /// How standard (11-bit) frames are read: servo (they are not the
        /// motor's; the default) or mit (legacy MIT).
        #[arg(long, value_parser = parse_ak60_mode)]
        mode: Option<exohal::ak60_cli::Mode>,
        /// Which shaft the servo feedback's position is of (firmware
        /// differs): output (the default) or rotor.
        #[arg(long, value_parser = exohal_ak60::plugin::parse_position_side)]
        position_side: Option<exohal_ak60::servo::PositionSide>,
        /// Legacy MIT replies' temperature byte: celsius (the default) or
        /// offset40.
        #[arg(long, value_parser = exohal_ak60::plugin::parse_temperature_byte)]
        temperature: Option<exohal_ak60::mit::TemperatureByte>,
    },
    /// Prints the `ID#DATA` of one command, as `cansend` takes it.
    ///
    /// Servo fields: duty, current_a, brake_current_a, velocity_rad_s,
    /// position_rad (with velocity_rad_s and acceleration_rad_s2: position
    /// and speed), origin=temporary|permanent. MIT fields: position_rad,
    /// velocity_rad_s, kp, kd, torque_nm (absent: 0), or
    /// special=enter|exit|zero (legacy firmware).
    Encode {
        /// servo or mit.
        #[arg(long, value_parser = parse_ak60_mode)]
        mode: exohal::ak60_cli::Mode,
        /// MIT framing: legacy (V1.x, V2) or v3.
        #[arg(long, default_value = "legacy", value_parser = parse_mit_firmware)]
        firmware: exohal::ak60_cli::MitFirmware,
        /// The driver id, 0-255 (decimal, or hex as 0x68).
        #[arg(long, value_parser = parse_driver_id)]
        id: u8,
        /// FIELD=VALUE, in SI units.
        #[arg(allow_hyphen_values = true)]
        fields: Vec<String>,
    },
    /// Talks to a motor: waits for its feedback, reports it and its rate,
    /// and leaves it released. Commands no motion. When nothing answers it
    /// says what to check and which other drive ids it heard.
    Probe {
        /// The bus: a CAN interface (can0) or an slcan adapter
        /// (slcan:/dev/ttyACM0).
        bus: String,
        /// The driver id (decimal, or hex as 0x68).
        #[arg(long, value_parser = parse_driver_id)]
        id: u8,
        /// servo or mit.
        #[arg(long, default_value = "servo", value_parser = parse_ak60_mode)]
        mode: exohal::ak60_cli::Mode,
        /// MIT framing: legacy (V1.x, V2) or v3.
        #[arg(long, default_value = "legacy", value_parser = parse_mit_firmware)]
        firmware: exohal::ak60_cli::MitFirmware,
        /// Which shaft the servo feedback's position is of: output or rotor.
        #[arg(long, default_value = "output", value_parser = exohal_ak60::plugin::parse_position_side)]
        position_side: exohal_ak60::servo::PositionSide,
        /// How long to listen, ms.
        #[arg(long, default_value_t = 1000)]
        listen_ms: u64,
        /// slcan adapters: the CAN bitrate, bit/s.
        #[arg(long, default_value_t = 1_000_000)]
        bitrate: u32,
        /// Print the report as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

fn parse_driver_id(s: &str) -> Result<u8, String> {
    let parsed = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => u8::from_str_radix(hex, 16),
        None => s.parse::<u8>(),
    };
    parsed.map_err(|_| format!("{s:?}: expected a driver id 0-255 (or 0x00-0xFF)"))
}

fn parse_ak60_mode(s: &str) -> Result<exohal::ak60_cli::Mode, String> {
    match s {
        "servo" => Ok(exohal::ak60_cli::Mode::Servo),
        "mit" => Ok(exohal::ak60_cli::Mode::Mit),
        other => Err(format!("{other:?}: expected servo or mit")),
    }
}

fn parse_mit_firmware(s: &str) -> Result<exohal::ak60_cli::MitFirmware, String> {
    match s {
        "legacy" => Ok(exohal::ak60_cli::MitFirmware::Legacy),
        "v3" => Ok(exohal::ak60_cli::MitFirmware::V3),
        other => Err(format!("{other:?}: expected legacy or v3")),
    }
}

fn camera(command: &CameraCommand) -> Result<()> {
    match command {
        CameraCommand::List { json } => {
            println!("{}", exohal::camera_cli::list(*json));
            Ok(())
        }
        CameraCommand::Probe {
            device,
            format,
            width,
            height,
            fps,
            seconds,
            json,
        } => {
            let request = exohal::camera_cli::request(format, *width, *height, *fps)
                .map_err(anyhow::Error::msg)?;
            let report = exohal::camera_cli::probe(device, request, *seconds)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            if *json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "{} ({}): {} {}x{}, {:.2} fps set, {:.2} fps measured over {} frames ({} did not decode)",
                    report.device,
                    report.card,
                    report.format,
                    report.width,
                    report.height,
                    report.fps_set,
                    report.fps_measured,
                    report.frames,
                    report.bad_frames
                );
            }
            Ok(())
        }
    }
}

fn classify(args: &ClassifyArgs) -> Result<()> {
    let registry = exohal::run::registry();
    let doc = exohal::camera_cli::classify(
        &registry,
        &exohal::camera_cli::ClassifyOptions {
            plugin: &args.classifier,
            sets: &args.sets,
            images: &args.images,
            index: args.index.as_deref(),
            width: args.size,
            height: args.size,
        },
    )
    .map_err(anyhow::Error::msg)?;
    for e in doc["errors"].as_array().into_iter().flatten() {
        eprintln!(
            "{}: {}",
            e["path"].as_str().unwrap_or(""),
            e["error"].as_str().unwrap_or("")
        );
    }
    if args.json {
        println!("{}", serde_json::to_string(&doc)?);
    } else {
        println!("{}", exohal::camera_cli::classify_text(&doc));
    }
    Ok(())
}

fn ak60(command: &Ak60Command) -> Result<()> {
    match command {
        Ak60Command::Decode {
            file,
            profile,
            motor,
            mode,
            position_side,
            temperature,
        } => {
            let mut options = match profile {
                Some(spec) => {
                    exohal::ak60_cli::options_from_profile(spec, *motor, profiles_dir().as_deref())
                        .map_err(anyhow::Error::msg)?
                }
                None => exohal::ak60_cli::DecodeOptions::default(),
            };
            options.mode = mode.unwrap_or(options.mode);
            options.position_side = position_side.unwrap_or(options.position_side);
            options.temperature = temperature.unwrap_or(options.temperature);
            let input: Box<dyn io::BufRead> = if file.as_os_str() == "-" {
                Box::new(io::stdin().lock())
            } else {
                Box::new(BufReader::new(
                    File::open(file).with_context(|| format!("cannot open {}", file.display()))?,
                ))
            };
            let mut out = BufWriter::new(io::stdout().lock());
            let counts = exohal::ak60_cli::decode(input, &mut out, &mut io::stderr(), &options)?;
            out.flush()?;
            eprintln!(
                "{}: {} frames decoded, {} lines or frames not understood (listed above)",
                file.display(),
                counts.decoded,
                counts.not_understood
            );
            Ok(())
        }
        Ak60Command::Encode {
            mode,
            firmware,
            id,
            fields,
        } => {
            let frame = exohal::ak60_cli::encode(*mode, *firmware, *id, fields)
                .map_err(anyhow::Error::msg)?;
            println!("{}", exohal_hal::can::format_candump(&frame));
            Ok(())
        }
        Ak60Command::Probe {
            bus,
            id,
            mode,
            firmware,
            position_side,
            listen_ms,
            bitrate,
            json,
        } => {
            let report = exohal::ak60_cli::probe(&exohal::ak60_cli::ProbeOptions {
                bus: bus.clone(),
                id: *id,
                mode: *mode,
                firmware: *firmware,
                position_side: *position_side,
                listen: std::time::Duration::from_millis(*listen_ms),
                bitrate: *bitrate,
            })
            .map_err(|e| anyhow::anyhow!("{e}"))?;
            if *json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "ak60 id {} on {} ({}): feedback {:.1} Hz; position {:.4} rad, velocity {:.3} rad/s, current {:.2} A, {:.0} °C, {}",
                    report.driver_id,
                    report.bus,
                    report.firmware,
                    report.feedback_hz,
                    report.position_rad,
                    report.velocity_rad_s,
                    report.current_a,
                    report.temperature_c,
                    match report.fault {
                        exohal_core::MotorFault::NoFault => "no error".to_string(),
                        f => format!(
                            "error: {}",
                            serde_json::to_value(f)?.as_str().unwrap_or("?")
                        ),
                    }
                );
            }
            Ok(())
        }
    }
}

#[derive(Subcommand)]
enum EmulateCommand {
    /// A BNO055 in UART mode (115200 8N1) following the simulated walker's
    /// hip on the paper's protocol in wall-clock time: page 0 and the page-1
    /// configuration registers, statuses, mode-switch and reset timing,
    /// calibration. Serves until Ctrl-C.
    Bno055(EmulateBno055Args),
    /// An AK60-6 behind an slcan (LAWICEL) adapter: open the port with any
    /// slcan client (python-can's slcan interface, slcand) at 1 Mbit/s and
    /// drive the motor as behind a CANable. Serves until Ctrl-C.
    Ak60(EmulateAk60Args),
}

#[derive(Args)]
struct EmulateAk60Args {
    /// The drive's id, 0-255 (decimal, or hex as 0x68).
    #[arg(long, default_value = "1", value_parser = parse_driver_id)]
    id: u8,
    /// Firmware: servo, mit (legacy framing) or mit-v3.
    #[arg(long, default_value = "servo")]
    mode: String,
    /// A fault to inject (repeatable): drop=P, silent=S, over-temperature=S,
    /// over-current=S, bus-off=S, hot=S, diverge=S (P a probability, S seconds
    /// from start; `overtemperature`, `overcurrent`, `busoff` still read).
    #[arg(long = "fault", value_name = "FAULT")]
    faults: Vec<String>,
    /// Seed of the drop fault.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Periodic feedback rate, Hz (servo and V3 firmware; 1-500).
    #[arg(long, default_value_t = 50.0)]
    feedback_hz: f64,
    /// Which shaft the feedback's position is of: output or rotor.
    #[arg(long, default_value = "output", value_parser = exohal_ak60::plugin::parse_position_side)]
    position_side: exohal_ak60::servo::PositionSide,
    /// Legacy MIT: reply on identifier 0 (old firmware's quirk).
    #[arg(long)]
    reply_on_id_zero: bool,
    /// Legacy MIT: 6-byte replies without temperature and error.
    #[arg(long)]
    six_byte_replies: bool,
}

#[derive(Args)]
struct EmulateBno055Args {
    /// A fault to inject (repeatable): drop=P, garbage=P, overrun=P[:BURST],
    /// slow=MS[:P], disconnect=S, silent=S.
    #[arg(long = "fault", value_name = "FAULT")]
    faults: Vec<String>,
    /// Seed of the walk, the faults and the sensor's calibration offsets.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The hip the sensor sits on: left or right.
    #[arg(long, default_value = "left", value_parser = parse_leg)]
    leg: exohal_core::Leg,
    /// The chip axis pointing up the thigh.
    #[arg(long, default_value = "-x", allow_hyphen_values = true)]
    up_axis: String,
    /// The chip axis pointing forward.
    #[arg(long, default_value = "+z", allow_hyphen_values = true)]
    forward_axis: String,
    /// The chip's tilt on the thigh, degrees (what a driver's
    /// standing_offset_deg then has to be).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    tilt_deg: f64,
}

fn parse_leg(s: &str) -> Result<exohal_core::Leg, String> {
    match s {
        "left" => Ok(exohal_core::Leg::Left),
        "right" => Ok(exohal_core::Leg::Right),
        other => Err(format!("{other:?}: expected left or right")),
    }
}

#[derive(Subcommand)]
enum Bno055Command {
    /// Brings the sensor up and reports chip id, firmware, self-test,
    /// calibration status and a few live samples.
    Probe {
        /// The serial port (`/dev/ttyUSB0`, `/dev/pts/N`).
        port: String,
        /// Prints the report as JSON.
        #[arg(long)]
        json: bool,
        /// How many samples, 100 ms apart.
        #[arg(long, default_value_t = 5)]
        samples: usize,
        /// Fusion mode: imu or ndof.
        #[arg(long, default_value = "imu", value_parser = parse_fusion)]
        fusion: exohal_bno055::sensor::FusionMode,
        /// Saves the calibration profile to this file if the sensor is fully
        /// calibrated by the last sample.
        #[arg(long, value_name = "FILE")]
        save_calibration: Option<PathBuf>,
    },
}

fn parse_fusion(s: &str) -> Result<exohal_bno055::sensor::FusionMode, String> {
    match s {
        "imu" => Ok(exohal_bno055::sensor::FusionMode::Imu),
        "ndof" => Ok(exohal_bno055::sensor::FusionMode::Ndof),
        other => Err(format!("{other:?}: expected imu or ndof")),
    }
}

fn emulate_ak60(args: &EmulateAk60Args) -> Result<()> {
    use exohal_ak60::emulator::{Ak60Emulator, EmulatorConfig, Firmware};
    let firmware = match args.mode.as_str() {
        "servo" => Firmware::Servo,
        "mit" => Firmware::MitLegacy,
        "mit-v3" => Firmware::MitV3,
        other => anyhow::bail!("--mode {other:?}: expected servo, mit or mit-v3"),
    };
    use exohal_ak60::faults::DriveFaults;
    let faults = DriveFaults::parse(&args.faults).map_err(anyhow::Error::msg)?;
    for warning in DriveFaults::old_spellings(&args.faults) {
        eprintln!("warning: --fault {warning}");
    }
    if !(1.0..=500.0).contains(&args.feedback_hz) {
        anyhow::bail!(
            "--feedback-hz {}: expected 1-500 (the drive's range)",
            args.feedback_hz
        );
    }
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())
            .context("cannot install the signal handler")?;
    }
    let (master, keep) = exohal_hal::serial::pty_pair().context("cannot open a pseudo-terminal")?;
    let path = master.slave_path().to_string();
    println!("{path}");
    io::stdout().flush()?;
    eprintln!(
        "AK60-6 emulator ({}, driver id {}) behind an slcan adapter on {path}; Ctrl-C stops.",
        args.mode, args.id
    );
    let drive = Ak60Emulator::new(EmulatorConfig {
        driver_id: args.id,
        firmware,
        feedback_hz: args.feedback_hz,
        position_side: args.position_side,
        reply_on_id_zero: args.reply_on_id_zero,
        six_byte_replies: args.six_byte_replies,
        ..EmulatorConfig::default()
    });
    exohal_ak60::slcan_server::serve(master, keep, drive, faults, args.seed, stop)
        .with_context(|| format!("serving {path}"))
}

fn emulate(command: &EmulateCommand) -> Result<()> {
    let args = match command {
        EmulateCommand::Bno055(args) => args,
        EmulateCommand::Ak60(args) => return emulate_ak60(args),
    };
    let axis = |name: &str, value: &str| {
        value
            .parse::<exohal_bno055::mounting::SignedAxis>()
            .map_err(|m| anyhow::anyhow!("--{name}: {m}"))
    };
    let mounting = exohal_bno055::mounting::Mounting::new(
        axis("up-axis", &args.up_axis)?,
        axis("forward-axis", &args.forward_axis)?,
        args.tilt_deg.to_radians(),
    )
    .map_err(|m| anyhow::anyhow!("--up-axis, --forward-axis: {m}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())
            .context("cannot install the signal handler")?;
    }
    let options = exohal::bno055_cli::EmulateOptions {
        faults: args.faults.clone(),
        seed: args.seed,
        leg: args.leg,
        mounting,
    };
    exohal::bno055_cli::emulate(&options, &mut io::stdout(), stop).map_err(anyhow::Error::msg)
}

fn bno055(command: &Bno055Command) -> Result<()> {
    let Bno055Command::Probe {
        port,
        json,
        samples,
        fusion,
        save_calibration,
    } = command;
    let report = exohal::bno055_cli::probe(
        port,
        *fusion,
        (*samples).max(1),
        save_calibration.as_deref(),
    )?;
    if *json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", exohal::bno055_cli::describe(&report));
    }
    if !report.self_test.passed {
        anyhow::bail!("self-test failed: {}", report.self_test.failed.join(", "));
    }
    Ok(())
}

#[derive(Args)]
struct RunArgs {
    /// Profile name (shipped, or in ./profiles) or path to a .toml file.
    #[arg(long, default_value = "sim")]
    profile: String,
    /// Overrides a profile key, e.g. --set run.mode=vision-off (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Stops after this many seconds of run time.
    #[arg(long)]
    duration: Option<f64>,
    /// Paces the run in real time (the real-time runner: absolute deadlines,
    /// a vision thread, jitter statistics). After a safety fault, type `arm`
    /// and Enter to re-arm once the fault has cleared.
    #[arg(long)]
    realtime: bool,
    /// Also writes the summary as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Records the run to this MCAP file (same as --set run.record=PATH); an
    /// existing file is never overwritten.
    #[arg(long, value_name = "PATH")]
    record: Option<PathBuf>,
    /// Injects a fault at T_S seconds of run time, e.g.
    /// imu.left:disconnect@5 (repeatable; see --help for every kind).
    #[arg(long = "fault", value_name = "DEVICE:KIND@T_S", long_help = exohal_hal::inject::FAULT_HELP)]
    faults: Vec<exohal_hal::FaultSpec>,
}

#[derive(Args)]
struct ReplayArgs {
    /// The MCAP recording.
    file: PathBuf,
    /// Confirms that the controller reproduces the recording bit for bit.
    #[arg(long)]
    check: bool,
    /// Counterfactual replay: re-classifies the recorded frames with this
    /// classifier plugin, re-runs the controller on the recorded IMU samples
    /// and motor feedback, and reports the steps whose gain changed and the
    /// precision of both runs. Needs --out.
    #[arg(long, value_name = "PLUGIN", requires = "out")]
    classifier: Option<String>,
    /// Overrides a key of the re-run's profile (repeatable), e.g.
    /// --set classifier.seed=7 or --set assist.gains.IS=1.6.
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "classifier")]
    set: Vec<String>,
    /// Where the counterfactual re-run is recorded (never overwritten).
    #[arg(long, value_name = "FILE.mcap")]
    out: Option<PathBuf>,
}

#[derive(Args)]
struct EvalArgs {
    /// The MCAP recordings, and folders of them (searched for *.mcap). With
    /// several, each is evaluated on its own core and the report has a line
    /// per file and the figures pooled over all.
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Writes DIR/steps.parquet (a row per scored step) and
    /// DIR/runs.parquet (a row per recording).
    #[arg(long, value_name = "DIR")]
    table: Option<PathBuf>,
    /// Also writes the analysis as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Writes PNG plots into this folder (terrain timeline, phase and
    /// reference, confusion matrix, SPARC per segment).
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// Breath-by-breath gas-analyser CSV: columns t_s (run time), VO2 and
    /// VCO2 (mL/min). Needs --mass and --rest.
    #[arg(long, value_name = "FILE.csv", requires_all = ["mass", "rest"])]
    metabolic: Option<PathBuf>,
    /// The wearer's mass, kg.
    #[arg(long, value_name = "KG")]
    mass: Option<f64>,
    /// The standing-rest window of the gas-analyser data, s (run time).
    #[arg(long, value_name = "START:END", allow_hyphen_values = true)]
    rest: Option<String>,
}

#[derive(Subcommand)]
enum ProfilesCommand {
    /// The shipped profiles and those in ./profiles.
    List,
    /// A profile as it resolves, after overrides, with every default.
    Show {
        /// Profile name or path.
        name: String,
        /// Overrides a key (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
}

#[derive(Subcommand)]
enum PluginsCommand {
    /// Every built-in plugin (name, device kinds, version and parameters),
    /// and the plugin search path.
    List,
    /// Loads a plugin library and prints what it provides (exit 0), or
    /// says why it is not a usable plugin (exit 1).
    Inspect {
        /// The library (`libexohal_example.so`).
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
}

fn profiles_dir() -> Option<PathBuf> {
    let dir = PathBuf::from("profiles");
    dir.is_dir().then_some(dir)
}

fn run(args: &RunArgs) -> Result<()> {
    let registry = exohal::run::registry();
    let mut set = args.set.clone();
    if let Some(d) = args.duration {
        set.push(format!("run.duration_s={d}"));
    }
    if let Some(path) = &args.record {
        let path = path
            .to_str()
            .context("the --record path is not valid UTF-8")?;
        // A TOML string, so that any path survives the override parser.
        set.push(format!("run.record={}", toml::Value::String(path.into())));
    }
    let mut profile =
        exohal::run::load_profile(&args.profile, &set, &registry, profiles_dir().as_deref())?;
    warn_about(&profile);
    profile.add_faults(&args.faults, &registry)?;
    // Ctrl-C and SIGTERM end the run cleanly: the runner ramps the motors to
    // zero and releases them, and the summary is still written.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())
            .context("cannot install the signal handler")?;
    }
    // Real hardware (or its wire-level emulators) runs in real time only.
    let hardware = exohal::run::hardware_section(&profile, &registry);
    if let (Some(section), false) = (&hardware, args.realtime) {
        eprintln!("{section} drives real hardware: running in real time");
    }
    let realtime = args.realtime || hardware.is_some();
    let pacing = if realtime {
        let r = &profile.run;
        exohal::run::Pacing::RealTime(exohal_hal::RealTimeConfig {
            rate_hz: r.rate_hz,
            duration_s: r.duration_s,
            spin_us: r.spin_us,
            fifo_priority: (r.fifo_priority > 0).then_some(r.fifo_priority),
            lock_memory: r.lock_memory,
            cpu: r.cpu,
        })
    } else {
        exohal::run::Pacing::Virtual
    };
    // The operator re-arms after a fault by typing `arm` (DESIGN §6).
    let rearm = Arc::new(AtomicBool::new(false));
    if realtime {
        let rearm = rearm.clone();
        std::thread::spawn(move || {
            for line in io::stdin().lines().map_while(Result::ok) {
                if line.trim() == "arm" {
                    rearm.store(true, Ordering::Relaxed);
                }
            }
        });
    }
    // The control loop only stores its progress; a thread of its own draws
    // the bar, so terminal output never runs inside a tick.
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{bar:40}] {percent:>3}% {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message(profile.origin.clone());
    let done = Arc::new(AtomicU64::new(0));
    let drawing = Arc::new(AtomicBool::new(true));
    let drawer = {
        let (bar, done, drawing) = (bar.clone(), done.clone(), drawing.clone());
        std::thread::spawn(move || {
            while drawing.load(Ordering::Relaxed) {
                bar.set_position(done.load(Ordering::Relaxed));
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
        })
    };
    let summary =
        exohal::run::run_profile(&profile, &registry, pacing, &stop, &rearm, &mut |share| {
            done.store((share * 1000.0) as u64, Ordering::Relaxed)
        });
    drawing.store(false, Ordering::Relaxed);
    let _ = drawer.join();
    bar.finish_and_clear();
    let summary = summary?;
    print!("{}", summary.render());
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, json + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    if let Some(e) = &summary.recording_error {
        anyhow::bail!("the recording failed: {e}");
    }
    if !summary.stop_errors.is_empty() {
        anyhow::bail!(
            "a device failed at stop: {}",
            summary.stop_errors.join("; ")
        );
    }
    if summary.interrupted {
        anyhow::bail!("interrupted: motors ramped to zero and released, summary written");
    }
    if !summary.device_failures.is_empty() {
        let failed: Vec<String> = summary
            .device_failures
            .iter()
            .map(|f| format!("{} at {:.2} s: {}", f.device, f.t_s, f.error))
            .collect();
        anyhow::bail!(
            "a device failed during the run (assistance was stopped, the run went on recorded): {}",
            failed.join("; ")
        );
    }
    Ok(())
}

fn profiles(command: &ProfilesCommand) -> Result<()> {
    let registry = exohal::run::registry();
    let dir = profiles_dir();
    match command {
        ProfilesCommand::List => {
            for (name, origin) in exohal_hal::profile::available(dir.as_deref()) {
                let description = exohal::run::load_profile(
                    &origin_spec(&name, &origin),
                    &[],
                    &registry,
                    dir.as_deref(),
                )
                .map(|p| p.description.unwrap_or_default())
                .unwrap_or_else(|e| format!("invalid: {e}"));
                println!("{name:<16} {origin:<28} {description}");
            }
        }
        ProfilesCommand::Show { name, set } => {
            let profile = exohal::run::load_profile(name, set, &registry, dir.as_deref())?;
            warn_about(&profile);
            println!("# {}", profile.origin);
            print!("{}", toml::to_string_pretty(&profile.resolved)?);
        }
    }
    Ok(())
}

/// The profile's warnings, on stderr.
fn warn_about(profile: &exohal_hal::Profile) {
    for warning in &profile.warnings {
        eprintln!("warning: {warning}");
    }
}

fn origin_spec(name: &str, origin: &str) -> String {
    if origin.starts_with("builtin:") {
        name.to_string()
    } else {
        origin.to_string()
    }
}

fn plugins(command: &PluginsCommand) -> Result<()> {
    if let PluginsCommand::Inspect { file, json } = command {
        let plugin = exohal_hal::dynamic::load(file)?;
        let text = if *json {
            serde_json::to_string_pretty(&exohal::plugins_cli::manifest_json(&plugin))?
        } else {
            exohal::plugins_cli::manifest_text(&plugin)
        };
        println!("{text}");
        return Ok(());
    }
    let registry = exohal::run::registry();
    for p in registry.plugins() {
        let info = p.info();
        let kinds: Vec<&str> = info.kinds.iter().map(|k| k.name()).collect();
        println!(
            "{} {} [{}]: {}",
            info.name,
            info.version,
            kinds.join(", "),
            info.summary
        );
        for kind in info.kinds {
            let params = p.parameters(*kind);
            let text = toml::to_string(&params).unwrap_or_default();
            let flat: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
            println!(
                "  {kind}: {}",
                if flat.is_empty() {
                    "(no parameters)".to_string()
                } else {
                    flat.join("; ")
                }
            );
        }
    }
    println!("faults (exohal run --fault DEVICE:KIND@T_S, or a profile's [[faults]]):");
    let mut listed: Vec<&[(&str, &str)]> = Vec::new();
    for target in exohal_hal::inject::FaultTarget::ALL {
        let kinds = target.kinds();
        if listed.iter().any(|k| std::ptr::eq(*k, kinds)) {
            continue;
        }
        listed.push(kinds);
        let devices: Vec<&str> = exohal_hal::inject::FaultTarget::ALL
            .iter()
            .filter(|t| std::ptr::eq(t.kinds(), kinds))
            .map(|t| t.path())
            .collect();
        println!("  {}:", devices.join(", "));
        for (kind, what) in kinds {
            println!("    {kind}: {what}");
        }
    }
    let dirs: Vec<String> = registry
        .search_path()
        .iter()
        .map(|d| d.display().to_string())
        .collect();
    println!(
        "plugin libraries are looked for in: {} (EXOHAL_PLUGIN_PATH, then the executable's folder)",
        dirs.join(", ")
    );
    // Listed, not loaded: loading runs a library's code (`inspect` does).
    let prefix = format!("{}exohal_", std::env::consts::DLL_PREFIX);
    let suffix = std::env::consts::DLL_SUFFIX;
    for dir in registry.search_path() {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut found: Vec<String> = entries
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&prefix) && n.ends_with(suffix))
            .collect();
        found.sort();
        for name in found {
            println!(
                "  {} (exohal plugins inspect it to see what it provides)",
                dir.join(name).display()
            );
        }
    }
    Ok(())
}

#[derive(Args)]
struct PhaseArgs {
    /// The recorded hip angle (CSV).
    #[arg(long)]
    input: PathBuf,
    /// Where to write the result (CSV); stdout if absent.
    #[arg(long)]
    output: Option<PathBuf>,
    /// Amplitude learning gain η, 1/s.
    #[arg(long)]
    eta: Option<f64>,
    /// Phase coupling gain νφ, 1/s.
    #[arg(long)]
    nu_phi: Option<f64>,
    /// Frequency learning gain νω, 1/s².
    #[arg(long)]
    nu_omega: Option<f64>,
    /// Number of harmonics besides the offset.
    #[arg(long)]
    harmonics: Option<usize>,
    /// Initial gait frequency, Hz.
    #[arg(long)]
    omega_init_hz: Option<f64>,
    /// Which ψ: the paper's Eqs. (6)-(7), or the smoothed one (default).
    #[arg(long, value_parser = ["paper", "smoothed"])]
    psi: Option<String>,
    /// Longest time constant of the smoothed ψ, s.
    #[arg(long)]
    psi_time_constant_s: Option<f64>,
}

impl PhaseArgs {
    fn options(&self) -> Result<PhaseOptions> {
        let mut oscillator = OscillatorConfig::default();
        let mut phase = PhaseConfig::default();
        if let Some(v) = self.eta {
            oscillator.eta = v;
        }
        if let Some(v) = self.nu_phi {
            oscillator.nu_phi = v;
        }
        if let Some(v) = self.nu_omega {
            oscillator.nu_omega = v;
        }
        if let Some(v) = self.harmonics {
            oscillator.harmonics = v;
        }
        if let Some(hz) = self.omega_init_hz {
            oscillator.omega_init_rad_s = std::f64::consts::TAU * hz;
        }
        if let Some(psi) = &self.psi {
            phase.psi = psi.parse::<PsiMode>().map_err(anyhow::Error::msg)?;
        }
        if let Some(v) = self.psi_time_constant_s {
            phase.psi_time_constant_s = v;
        }
        Ok(PhaseOptions { oscillator, phase })
    }
}

fn phase(args: &PhaseArgs) -> Result<()> {
    let options = args.options()?;
    let input =
        File::open(&args.input).with_context(|| format!("cannot open {}", args.input.display()))?;
    let stderr = io::stderr().lock();
    let summary = match &args.output {
        Some(path) => {
            let file =
                File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
            run_phase(
                BufReader::new(input),
                BufWriter::new(file),
                stderr,
                &options,
            )
        }
        None => run_phase(
            BufReader::new(input),
            BufWriter::new(io::stdout().lock()),
            stderr,
            &options,
        ),
    }
    .with_context(|| format!("{}", args.input.display()))?;
    let mut err = io::stderr().lock();
    writeln!(
        err,
        "exohal phase: {} rows, {} skipped, {} step starts",
        summary.rows, summary.skipped, summary.steps
    )?;
    Ok(())
}

fn replay(args: &ReplayArgs) -> Result<()> {
    let registry = exohal::run::registry();
    if let (Some(classifier), Some(out)) = (&args.classifier, &args.out) {
        let stop = Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(signal, stop.clone())
                .context("cannot install the signal handler")?;
        }
        let bar = ProgressBar::new(1000);
        bar.set_message(format!(
            "re-running {} with {classifier}",
            args.file.display()
        ));
        let report = exohal::replay::counterfactual(
            &args.file,
            classifier,
            &args.set,
            out,
            &registry,
            &stop,
            &mut |share| bar.set_position((share * 1000.0) as u64),
        )
        .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        print!("{}", report.render());
        println!("re-run recorded to {}", out.display());
        if !args.check {
            return Ok(());
        }
    }
    if !args.check {
        anyhow::bail!(
            "say what to do with {}: --check, or --classifier PLUGIN --out FILE",
            args.file.display()
        );
    }
    let report = exohal::replay::check(&args.file, &registry)?;
    if let Some(why) = &report.truncated {
        eprintln!(
            "exohal: {}: the file ends early ({why}); checked what it holds",
            args.file.display()
        );
    }
    match &report.divergence {
        None => {
            println!(
                "{}: reproduced bit for bit: {} ticks, {} recorded outputs compared",
                args.file.display(),
                report.ticks,
                report.compared
            );
            Ok(())
        }
        Some(d) => anyhow::bail!("{}: {d}", args.file.display()),
    }
}

fn eval(args: &EvalArgs) -> Result<()> {
    let inputs = exohal::study::inputs(&args.files);
    let metabolic = match (&args.metabolic, args.mass, &args.rest) {
        (Some(csv), Some(mass_kg), Some(rest)) => {
            anyhow::ensure!(
                inputs.len() == 1,
                "--metabolic is one wearer's gas-analyser data for one recording; {} recordings were given",
                inputs.len()
            );
            let text =
                std::fs::read_to_string(csv).with_context(|| format!("{}", csv.display()))?;
            let samples = exohal::eval::parse_metabolic_csv(&text, &csv.display().to_string())
                .map_err(anyhow::Error::msg)?;
            let (a, b) = rest
                .split_once(':')
                .and_then(|(a, b)| {
                    Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?))
                })
                .filter(|(a, b)| a < b)
                .with_context(|| {
                    format!("--rest {rest}: expected START:END in seconds, START < END")
                })?;
            anyhow::ensure!(
                mass_kg.is_finite() && mass_kg > 0.0,
                "--mass {mass_kg}: expected a positive mass in kg"
            );
            Some(exohal::eval::Metabolic {
                samples,
                mass_kg,
                rest_s: (a, b),
            })
        }
        _ => None,
    };
    let bar = ProgressBar::new(1000);
    let (results, pooled) = if let [input] = inputs.as_slice() {
        if let Some(problem) = &input.problem {
            anyhow::bail!("{}: {problem}", input.name);
        }
        bar.set_message(format!("analysing {}", input.name));
        let result = exohal::study::evaluate_file(&input.path, metabolic.as_ref(), &mut |share| {
            bar.set_position((share * 1000.0) as u64)
        })
        .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        print!("{}", result.evaluation.render());
        if let Some(path) = &args.json {
            let text = serde_json::to_string_pretty(&result.evaluation)?;
            std::fs::write(path, text + "\n").with_context(|| format!("{}", path.display()))?;
        }
        (vec![Ok(result)], None)
    } else {
        bar.set_message(format!("analysing {} recordings", inputs.len()));
        let threads = std::thread::available_parallelism().map_or(1, usize::from);
        let results = exohal::study::evaluate_all(&inputs, threads, &|share| {
            bar.set_position((share * 1000.0) as u64)
        });
        bar.finish_and_clear();
        let ok: Vec<&exohal::eval::Evaluation> =
            results.iter().flatten().map(|r| &r.evaluation).collect();
        let pooled = exohal::study::pool(&ok);
        print!("{}", exohal::study::render(&inputs, &results, &pooled));
        if let Some(path) = &args.json {
            let files: Vec<serde_json::Value> = inputs
                .iter()
                .zip(&results)
                .map(|(input, r)| match r {
                    Ok(r) => serde_json::json!({
                        "file": input.name,
                        "profile": r.info.profile,
                        "mode": r.info.mode,
                        "seed": r.info.seed,
                        "evaluation": r.evaluation,
                    }),
                    Err(e) => serde_json::json!({"file": input.name, "error": e}),
                })
                .collect();
            let doc = serde_json::json!({"files": files, "pooled": pooled});
            let text = serde_json::to_string_pretty(&doc)?;
            std::fs::write(path, text + "\n").with_context(|| format!("{}", path.display()))?;
        }
        (results, Some(pooled))
    };
    if let Some(dir) = &args.plots {
        for (input, result) in inputs.iter().zip(&results) {
            let Ok(r) = result else { continue };
            // One recording: its plots in DIR; several: each in its own
            // folder, DIR/<index>-<name>.
            let into = if inputs.len() == 1 {
                dir.clone()
            } else {
                let stem = input
                    .path
                    .file_stem()
                    .map_or("run".into(), |s| s.to_string_lossy().into_owned());
                let index = inputs.iter().position(|i| i == input).unwrap_or(0);
                dir.join(format!("{index:03}-{stem}"))
            };
            let written = exohal::plots::write_plots(&into, &r.evaluation, &r.series)
                .map_err(anyhow::Error::msg)?;
            for p in written {
                println!("plot: {}", p.display());
            }
        }
    }
    if let Some(dir) = &args.table {
        let files: Vec<exohal::table::EvaluatedFile<'_>> = inputs
            .iter()
            .zip(&results)
            .filter_map(|(input, r)| {
                let r = r.as_ref().ok()?;
                Some(exohal::table::EvaluatedFile {
                    file: &input.name,
                    profile: r.info.profile.as_deref(),
                    mode: r.info.mode.as_deref(),
                    seed: r.info.seed,
                    evaluation: &r.evaluation,
                    steps: &r.steps,
                })
            })
            .collect();
        for p in exohal::table::write_tables(dir, &files).map_err(anyhow::Error::msg)? {
            println!("table: {}", p.display());
        }
    }
    let failed = results.iter().filter(|r| r.is_err()).count();
    drop(pooled);
    anyhow::ensure!(
        failed == 0,
        "{failed} of {} recordings could not be evaluated (named above)",
        inputs.len()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Phase(args) => phase(args),
        Command::Run(args) => run(args),
        Command::Replay(args) => replay(args),
        Command::Eval(args) => eval(args),
        Command::Profiles(c) => profiles(c),
        Command::Plugins(c) => plugins(c),
        Command::Emulate(c) => emulate(c),
        Command::Bno055(c) => bno055(c),
        Command::Ak60(c) => ak60(c),
        Command::Camera(c) => camera(c),
        Command::Classify(args) => classify(args),
        Command::Dataset(c) => dataset(c),
        Command::Train(args) => train(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("exohal: {e:#}");
            ExitCode::FAILURE
        }
    }
}
