//! One module per subcommand, and what they share: reading data sets and
//! opening runs with the flags' options.

mod eval;
mod export;
mod labels;
mod plots;
mod predict;
mod predict_bag;
mod simulate;
mod train;
mod trajectory;

use std::path::Path;

use anyhow::Result;
use dice_data::Dataset;
use dice_data::tum::{CameraMount, MotionError, ReadOptions};
use dice_eval::baseline::Method;
use dice_train::Predictor;

use crate::backend;
use crate::cli::{Cli, Command, Compute, DataOptions, RunArgs, Simulate};

/// Runs the parsed command line, with what it reads protected from what it writes:
/// its own new outputs (a run it trains, the figure `plot-training` redraws) are its
/// to replace, and an output file that would replace something inside an input is
/// refused before any work.
pub fn run(cli: Cli) -> Result<()> {
    dice_data::atomic::protect_inputs(&inputs_of(&cli.command));
    let default_figure;
    let (own, files): (Option<&Path>, Vec<(&str, &Path)>) = match &cli.command {
        Command::Train(a) if a.resume.is_none() => (Some(&a.out), vec![]),
        Command::FineTune(a) => (Some(&a.out), vec![]),
        Command::PlotTraining(a) => {
            default_figure = a.run.join("training.png");
            let figure = a.out.as_deref().unwrap_or(&default_figure);
            (Some(figure), vec![("--out", figure)])
        }
        Command::Predict(a) => (None, a.output.iter().map(|o| ("-o", o.as_path())).collect()),
        Command::Labels(a) => (None, a.output.iter().map(|o| ("-o", o.as_path())).collect()),
        Command::Export(a) => (None, vec![("--onnx", a.onnx.as_path())]),
        Command::Trajectory(a) => (None, a.plot.iter().map(|o| ("--plot", o.as_path())).collect()),
        _ => (None, vec![]),
    };
    // A run trained inside the data it reads would join that data set (its figures are
    // images a folder walk finds): refused, as every other output inside an input is.
    let trained_on = match &cli.command {
        Command::Train(a) if a.resume.is_none() => a.flags.data.as_deref().map(|d| (&a.out, d)),
        Command::FineTune(a) => a.flags.data.as_deref().map(|d| (&a.out, d)),
        _ => None,
    };
    if let Some((out, data)) = trained_on {
        let folder = if data.is_file() {
            data.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
        } else {
            data
        };
        if dice_data::atomic::input_holding(out, &[folder])?.is_some() {
            anyhow::bail!(
                "--out {}: lies inside the data it trains on, {}; write the run elsewhere (its files would join \
                 the data set)",
                out.display(),
                folder.display()
            );
        }
    }
    if let Some(path) = own {
        dice_data::atomic::own_output(path)?;
    }
    for (flag, path) in files {
        dice_data::atomic::check_outside_inputs(path).map_err(|e| anyhow::anyhow!("{flag} {}: {e}", path.display()))?;
    }
    match cli.command {
        Command::Simulate(Simulate::Light(args)) => simulate::light(args),
        Command::Simulate(Simulate::Vo(args)) => simulate::vo(args),
        Command::Train(args) => train::train(args, &cli.compute),
        Command::FineTune(args) => train::fine_tune(args, &cli.compute),
        Command::Eval(args) => eval::eval(args, &cli.compute),
        Command::Predict(args) => predict::predict(args, &cli.compute),
        Command::Trajectory(args) => trajectory::trajectory(args, &cli.compute),
        Command::PlotTraining(args) => plots::plot_training(args),
        Command::Labels(args) => labels::labels(args),
        Command::Export(args) => export::export(args, &cli.compute),
    }
}

/// What a command reads: its data, runs, configs, estimates and `file:` baselines.
/// (A resumed run is its own output, and is not among them.)
fn inputs_of(command: &Command) -> Vec<&Path> {
    fn data(o: &DataOptions) -> impl Iterator<Item = &Path> {
        o.estimate.as_deref().into_iter()
    }
    fn files(baselines: &[String]) -> impl Iterator<Item = &Path> {
        baselines.iter().flat_map(|b| b.split(',')).filter_map(|m| m.strip_prefix("file:")).map(Path::new)
    }
    let mut inputs: Vec<&Path> = Vec::new();
    match command {
        Command::Simulate(_) => {}
        Command::Train(a) => inputs
            .extend(a.config.as_deref().into_iter().chain(a.flags.data.as_deref()).chain(data(&a.flags.data_options))),
        Command::FineTune(a) => inputs.extend(
            [a.model.as_path(), a.config.as_path()]
                .into_iter()
                .chain(a.flags.data.as_deref())
                .chain(data(&a.flags.data_options)),
        ),
        Command::Eval(a) => {
            inputs.extend(
                [a.scoring.run.model.as_path(), a.scoring.data.as_path()].into_iter().chain(data(&a.data_options)),
            );
            inputs.extend(files(&a.scoring.baseline));
        }
        Command::Trajectory(a) => {
            inputs.extend(
                [a.scoring.run.model.as_path(), a.scoring.data.as_path()].into_iter().chain(data(&a.data_options)),
            );
            inputs.extend(files(&a.scoring.baseline));
        }
        Command::Predict(a) => inputs.extend(
            std::iter::once(a.run.model.as_path())
                .chain(a.paths.iter().map(|p| p.as_path()))
                .chain(a.bag.as_deref())
                .chain(data(&a.data_options)),
        ),
        Command::PlotTraining(a) => inputs.push(&a.run),
        Command::Labels(a) => inputs.extend(std::iter::once(a.data.as_path()).chain(data(&a.data_options))),
        Command::Export(a) => inputs.push(&a.model),
    }
    inputs
}

/// Says on stderr how many of a sequence's frames `set` (read from `path`) has no
/// sample for, and why: a sample is a motion, which ends at an associated frame after another.
fn note_unpredicted_frames(path: &Path, set: &Dataset) {
    let Some((listed, associated)) = set.association else { return };
    let motions = associated.saturating_sub(1);
    let mut why = vec![];
    if listed > associated {
        why.push(format!("{} have no ground-truth and estimated pose within the time tolerance", listed - associated));
    }
    if associated > 0 {
        why.push("the first associated one starts the first motion".into());
    }
    if set.len() < motions {
        why.push(format!("--frames keeps {} of the {motions} motions", set.len()));
    }
    if set.len() < listed {
        eprintln!("{}: {} samples of its {listed} frames ({})", path.display(), set.len(), why.join("; "));
    }
}

/// How TUM sequences are read, from the flags.
fn read_options(o: &DataOptions) -> ReadOptions {
    ReadOptions {
        max_difference: o.max_time_difference.unwrap_or(ReadOptions::default().max_difference),
        motion: if o.full_motion { MotionError::Full } else { MotionError::Planar },
        estimate: o.estimate.clone(),
        mount: o.camera_mount.map(Into::into),
        frames: o.frames.clone(),
    }
}

/// Reads a labelled data set or TUM sequence.
fn read_dataset(path: &Path, o: &DataOptions) -> Result<Dataset> {
    let data = dice_data::dataset::read_dataset(path, &read_options(o))?;
    note_unpredicted_frames(path, &data);
    Ok(data)
}

/// How a sequence scored or predicted by `predictor`'s run is read: the flags, and where
/// a flag is not given what the run recorded at training (run.json: the camera mount,
/// 6-DoF errors, the association's largest time difference), so that its labels are
/// taken as the run's were; a flag that contradicts the run is refused with both. `data`
/// is what will be read with them, where it is one data set: a labelled one takes no
/// association, so an overriding `--max-time-difference` is noted only for a sequence.
fn read_options_for_run(o: &DataOptions, predictor: &Predictor, data: Option<&Path>) -> Result<ReadOptions> {
    let run = predictor.run();
    let info = predictor.training_read_options()?;
    let contradicts = |flag: String, recorded: String| {
        anyhow::anyhow!(
            "{flag} contradicts the run in {}, trained with {recorded} (run.json): leave the flag out to \
             read the data as the run's training data was read",
            run.path.display()
        )
    };
    let name = |m: CameraMount| if m == CameraMount::Down { "down" } else { "forward" };
    let mount = match (o.camera_mount.map(CameraMount::from), info.mount) {
        (Some(given), Some(recorded)) if given != recorded => {
            return Err(contradicts(
                format!("--camera-mount {}", name(given)),
                format!("--camera-mount {}", name(recorded)),
            ));
        }
        (given, recorded) => given.or(recorded),
    };
    let recorded_full = info.motion == MotionError::Full;
    // The association's tolerance changes which frames are scored, not what a label
    // means (as the mount and the 6-DoF choice do): another value overrides the run's, said.
    // A labelled set, or a bag (which must be labelled first): no association to note.
    let labelled = data.is_some_and(|d| {
        dice_data::dataset::sequence_of_index(d).is_none()
            && (d.is_file() || d.join("labels.csv").is_file() || dice_data::bag::is_bag(d))
    });
    if let Some(given) = o.max_time_difference
        && given != info.max_difference
        && !labelled
    {
        eprintln!(
            "note: --max-time-difference {given} overrides the run's {} (run.json): frames are associated as \
             its training data's were not",
            info.max_difference
        );
    }
    if o.full_motion && !recorded_full {
        return Err(contradicts("--full-motion".into(), "planar errors".into()));
    }
    Ok(ReadOptions {
        max_difference: o.max_time_difference.unwrap_or(info.max_difference),
        motion: if o.full_motion || recorded_full { MotionError::Full } else { MotionError::Planar },
        estimate: o.estimate.clone(),
        mount,
        frames: o.frames.clone(),
    })
}

/// Fails where the output `path` (given as `flag`) lies inside the run directory `run`,
/// which is dice's record of the training (its manifest checks what it holds).
fn refuse_inside_run(flag: &str, path: &Path, run: &Path) -> Result<()> {
    if dice_data::atomic::resolved(path)?.starts_with(dice_data::atomic::resolved(run)?) {
        anyhow::bail!(
            "{flag} {}: lies inside the run {}, which is dice's record of the training: write elsewhere",
            path.display(),
            run.display()
        );
    }
    Ok(())
}

/// Opens the run `--model` on the flags' device, with its guard with `--guard`.
fn open_predictor(run: &RunArgs, compute: &Compute) -> Result<Predictor> {
    let device = backend::device(compute.backend, compute.threads)?;
    Ok(Predictor::open(&run.model, &device)?.with_guard_if(run.guard)?)
}

/// The baselines named by `--baseline` (empty names skipped).
fn parse_methods(names: &[String]) -> Result<Vec<Method>> {
    names.iter().filter(|b| !b.trim().is_empty()).map(|b| Method::parse(b).map_err(anyhow::Error::msg)).collect()
}
