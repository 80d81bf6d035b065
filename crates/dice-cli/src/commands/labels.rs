//! `dice labels`: the labels dice trains on, for any data set it reads; for a
//! ROS 2 bag, a labelled data set made of it (frames and labels.csv).

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result, bail};
use dice_data::bag::{BagTopics, is_bag, topic_listing};

use crate::cli::Labels;

pub fn labels(args: Labels) -> Result<()> {
    if is_bag(&args.data) {
        return bag_labels(&args);
    }
    let data = super::read_dataset(&args.data, &args.data_options)?;
    let csv = dice_data::dataset::labels_csv(&data);
    match &args.output {
        Some(path) => {
            dice_data::atomic::write_atomic(path, &csv).with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {} labels (p = {}) to {}", data.len(), data.p, path.display());
        }
        None => std::io::stdout().lock().write_all(&csv).context("writing the labels to stdout")?,
    }
    Ok(())
}

/// A bag's frames as `OUT/frames/NNNNNN.png` and its labels as the `-o` file in OUT.
/// Nothing is left behind on an error: the frames go into a temporary folder that
/// becomes `frames/` only once every message was read, and labels.csv is written last.
fn bag_labels(args: &Labels) -> Result<()> {
    let (Some(image), Some(groundtruth), Some(estimate)) =
        (&args.image_topic, &args.groundtruth_topic, &args.estimate_topic)
    else {
        bail!(
            "{}: a bag needs --image-topic, --groundtruth-topic and --estimate-topic; it has {}",
            args.data.display(),
            topic_listing(&args.data)?
        );
    };
    let Some(output) = &args.output else {
        bail!("{}: a bag's labels need -o DIR/labels.csv (its frames are written beside it)", args.data.display());
    };
    let out = output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let frames = out.join("frames");
    // symlink_metadata: a link to nothing is there too, and would fail the rename at the end.
    if std::fs::symlink_metadata(&frames).is_ok() {
        bail!("{}: already exists; dice writes a bag's frames into a new folder", frames.display());
    }
    dice_data::atomic::check_outside_inputs(output).map_err(|e| anyhow::anyhow!("-o {}: {e}", output.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let temporary = out.join(format!(".frames.tmp-{}", std::process::id()));
    std::fs::create_dir(&temporary).with_context(|| format!("creating {}", temporary.display()))?;
    // An interrupt removes it with the other temporary files.
    dice_data::atomic::unfinished_file(&temporary);
    let topics = BagTopics { image: image.clone(), groundtruth: groundtruth.clone(), estimate: estimate.clone() };
    let options = super::read_options(&args.data_options);
    let made = dice_data::tum::read_bag_sequence(&args.data, &topics, out, &temporary, &options)
        .map_err(anyhow::Error::from)
        .and_then(|data| {
            std::fs::rename(&temporary, &frames).with_context(|| format!("renaming into {}", frames.display()))?;
            // Until labels.csv is in place the frames are unfinished: an interrupt removes them.
            dice_data::atomic::unfinished_file(&frames);
            let written = dice_data::atomic::write_atomic(output, &dice_data::dataset::labels_csv(&data))
                .with_context(|| format!("writing {}", output.display()));
            if written.is_err() {
                let _ = std::fs::remove_dir_all(&frames);
            }
            dice_data::atomic::finished(&frames);
            written.map(|_| data)
        });
    let _ = std::fs::remove_dir_all(&temporary);
    dice_data::atomic::finished(&temporary);
    let data = made?;
    eprintln!(
        "wrote {} labels (p = {}) to {} and their frames to {}",
        data.len(),
        data.p,
        output.display(),
        frames.display()
    );
    Ok(())
}
