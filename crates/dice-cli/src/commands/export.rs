//! `dice export`: a trained run as one ONNX graph.

use anyhow::{Context, Result};

use crate::cli::{Compute, Export};

pub fn export(args: Export, compute: &Compute) -> Result<()> {
    let device = crate::backend::device(compute.backend, compute.threads)?;
    super::refuse_inside_run("--onnx", &args.onnx, &args.model)?;
    let mut predictor = dice_train::Predictor::open(&args.model, &device)?;
    if let Some(method) = args.method {
        predictor = predictor.with_method(method)?;
    }
    let (bound, shift) = predictor.method_inputs();
    let additions = dice_onnx::Additions {
        method: predictor.method(),
        cramer_rao_factor: if bound { Some(predictor.mixed_bound_factor()?) } else { None },
    };
    let bytes = dice_onnx::export_onnx(predictor.model(), additions)
        .with_context(|| format!("exporting {}", args.model.display()))?;
    dice_data::atomic::write_atomic(&args.onnx, &bytes).with_context(|| format!("writing {}", args.onnx.display()))?;
    let (h, w) = predictor.input_shape();
    let p = predictor.p();
    let mut extra = String::new();
    if bound {
        extra += &format!(", `{}` N×{p}×{p}", dice_onnx::BOUND);
    }
    if shift {
        extra += &format!(", `{}` N×{p}", dice_onnx::SHIFT);
    }
    let carry_over = if predictor.has_carry_over() {
        format!(
            " and `{}` N×{p}×{p} (each frame's A_i; `{}` is the covariance of e_i − A_i e_{{i−1}})",
            dice_onnx::CARRY_OVER,
            dice_onnx::OUTPUT
        )
    } else {
        String::new()
    };
    eprintln!(
        "wrote {} (method {}; {} bytes, ONNX opset {}): inputs `{}` N×{}×{h}×{w}{extra}, output `{}` N×{p}×{p}{carry_over}",
        args.onnx.display(),
        predictor.method().name(),
        bytes.len(),
        dice_onnx::OPSET,
        dice_onnx::INPUT,
        predictor.input_frames(),
        dice_onnx::OUTPUT
    );
    Ok(())
}
