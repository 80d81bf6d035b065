//! `dice simulate light`.

use anyhow::Result;
use dice_sim::light::{LightConfig, simulate_light};

use crate::cli::SimulateLight;

pub fn light(args: SimulateLight) -> Result<()> {
    let cfg = LightConfig { n: args.n, seed: args.seed, map_seed: args.map_seed, map_size: args.map_size, ..Default::default() };
    let summary = simulate_light(&cfg, &args.out)?;
    println!(
        "wrote {} samples to {} (mean trace of the true covariance {:.3e} m²)",
        summary.n,
        args.out.display(),
        summary.mean_trace
    );
    Ok(())
}
