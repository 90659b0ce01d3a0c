//! The `exohal` command line: the subcommands and where each one lives. A
//! command is a module of [`commands`] with its arguments and its run
//! function, a thin front over the libraries; messages go to stderr, data
//! to stdout or the named file.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod commands;
use commands::{
    ak60, bno055, camera, classify, dataset, emulate, eval, phase, plugins, profiles, replay, run,
    train, vote,
};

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
    Phase(phase::PhaseArgs),
    /// Runs the decision stage (the controller's own, `assist.decision`)
    /// offline on a classifier's per-frame outputs, and scores it.
    ///
    /// Input: CSV with header `t_s,IS,LG,DS[,truth]`, or Zhang et al.
    /// 2019's `frame,p_LG,p_US,p_DS,p_UR,p_DR,label` unchanged. Step starts
    /// every `--step-period` s (the right leg half a period after the left)
    /// or from `--steps`. With truth: per-class precision (Eq. 11), steady
    /// and transition accuracy, confusion, beside the paper's vote's.
    Vote(vote::VoteArgs),
    /// Runs the controller on a hardware profile and prints a summary.
    ///
    /// Simulated profiles run in virtual time, as fast as the CPU allows;
    /// the same seed gives the same run, bit for bit.
    Run(run::RunArgs),
    /// Re-runs a recording (`exohal run --record`).
    ///
    /// `--check` re-runs the controller on the recorded IMU samples, motor
    /// feedback and classifications and confirms that every recorded
    /// decision and command is reproduced bit for bit, or reports the first
    /// divergence (time, channel, field, both values) and exits non-zero.
    Replay(replay::ReplayArgs),
    /// The paper's analysis of a recording: per-step precision with the
    /// confusion matrix, accuracy around transitions, per-frame precision,
    /// per segment steps, cadence, peak swing velocity and SPARC, and with
    /// gas-analyser data the net metabolic power and cost of transport.
    Eval(eval::EvalArgs),
    /// Lists the profiles, or shows one resolved.
    #[command(subcommand)]
    Profiles(profiles::ProfilesCommand),
    /// Lists the plugins.
    #[command(subcommand)]
    Plugins(plugins::PluginsCommand),
    /// Serves a wire-level emulator of a device on a new pseudo-terminal and
    /// prints its path (`/dev/pts/N`) as the first line, for any client.
    #[command(subcommand)]
    Emulate(emulate::EmulateCommand),
    /// Bring-up tools for a Bosch BNO055 on a serial port.
    #[command(subcommand)]
    Bno055(bno055::Bno055Command),
    /// Bus tools for the T-Motor AK60-6 on CAN.
    #[command(subcommand)]
    Ak60(ak60::Ak60Command),
    /// V4L2 cameras: what is attached, and what one delivers.
    #[command(subcommand)]
    Camera(camera::CameraCommand),
    /// Every image of a folder through a classifier plugin: per-image
    /// predictions and, when the images are labelled (sub-folders IS/, LG/,
    /// DS/ or a CSV index), the confusion matrix and per-class precision.
    /// Images that do not decode are reported by name and the rest go on.
    Classify(classify::ClassifyArgs),
    /// Training data for terrain classifiers.
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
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
    Train(train::TrainArgs),
}

use std::io::Write;

fn main() -> ExitCode {
    // `--fault`'s help lists what each plugin can inject, so it is made
    // from the registry, not written here.
    let fault_help = exohal::builtin::registry().fault_help();
    let command = <Cli as clap::CommandFactory>::command().mut_subcommand("run", |run| {
        run.mut_arg("faults", |arg| arg.long_help(fault_help))
    });
    let cli = match <Cli as clap::FromArgMatches>::from_arg_matches(&command.get_matches()) {
        Ok(cli) => cli,
        Err(e) => e.exit(),
    };
    let result = match &cli.command {
        Command::Phase(args) => phase::phase(args),
        Command::Vote(args) => vote::vote(args),
        Command::Run(args) => run::run(args),
        Command::Replay(args) => replay::replay(args),
        Command::Eval(args) => eval::eval(args),
        Command::Profiles(c) => profiles::profiles(c),
        Command::Plugins(c) => plugins::plugins(c),
        Command::Emulate(c) => emulate::emulate(c),
        Command::Bno055(c) => bno055::bno055(c),
        Command::Ak60(c) => ak60::ak60(c),
        Command::Camera(c) => camera::camera(c),
        Command::Classify(args) => classify::classify(args),
        Command::Dataset(c) => dataset::dataset(c),
        Command::Train(args) => train::train(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // A closed terminal (SIGHUP) must not turn the exit status
            // into a panic's.
            let _ = writeln!(std::io::stderr(), "exohal: {e:#}");
            ExitCode::FAILURE
        }
    }
}
