//! `dice export`: a trained run as one ONNX graph.

use anyhow::{Context, Result};

use crate::cli::{Compute, Export};

pub fn export(args: Export, compute: &Compute) -> Result<()> {
    let device = crate::backend::device(compute.backend, compute.threads)?;
    let predictor = dice_train::Predictor::open(&args.model, &device)?;
    let bytes = if args.cramer_rao {
        dice_onnx::export_onnx_with_bound(predictor.model(), predictor.cramer_rao_factor()?)
    } else {
        dice_onnx::export_onnx(predictor.model())
    }
    .with_context(|| format!("exporting {}", args.model.display()))?;
    dice_data::atomic::write_atomic(&args.onnx, &bytes).with_context(|| format!("writing {}", args.onnx.display()))?;
    let (h, w) = predictor.input_shape();
    let p = predictor.p();
    let bound = if args.cramer_rao { format!(" and `{}` N×{p}×{p}", dice_onnx::BOUND) } else { String::new() };
    eprintln!(
        "wrote {} ({} bytes, ONNX opset {}): input `{}` N×{}×{h}×{w}{bound}, output `{}` N×{p}×{p}",
        args.onnx.display(),
        bytes.len(),
        dice_onnx::OPSET,
        dice_onnx::INPUT,
        predictor.input_frames(),
        dice_onnx::OUTPUT
    );
    Ok(())
}
