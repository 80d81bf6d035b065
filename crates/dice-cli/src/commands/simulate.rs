//! `dice simulate light` and `dice simulate vo`.

use anyhow::Result;
use dice_sim::light::{LightConfig, simulate_light};
use dice_sim::vo::{Scenario, VoConfig, simulate_vo};

use crate::cli::{SimulateLight, SimulateVo, VoScenario};

pub fn light(args: SimulateLight) -> Result<()> {
    let cfg = LightConfig {
        n: args.n,
        seed: args.seed,
        map_seed: args.map_seed,
        map_size: args.map_size,
        ..Default::default()
    };
    let summary = simulate_light(&cfg, &args.out)?;
    crate::out::note(format!(
        "wrote {} samples to {} (mean trace of the true covariance {:.3e} m²)",
        summary.n,
        args.out.display(),
        summary.mean_trace
    ));
    Ok(())
}

pub fn vo(args: SimulateVo) -> Result<()> {
    let scenario = match args.scenario {
        VoScenario::Static => Scenario::Static,
        VoScenario::WhiteWall => Scenario::WhiteWall,
        VoScenario::Dynamic => Scenario::Dynamic,
        VoScenario::UnseenDynamic => Scenario::UnseenDynamic,
    };
    let defaults = VoConfig::default();
    let camera = dice_sim::vo::Camera { distortion: args.lens_distortion, ..defaults.camera };
    let cfg = VoConfig {
        n: args.n,
        seed: args.seed,
        floor_seed: args.floor_seed,
        scenario,
        camera,
        crossing_gap: args.crossing_gap,
        ..defaults
    };
    let s = simulate_vo(&cfg, &args.out)?;
    let mm = |v: [f64; 3]| format!("{:.3} mm, {:.3} mm, {:.3} mrad", v[0] * 1e3, v[1] * 1e3, v[2] * 1e3);
    crate::out::note(format!(
        "wrote {} measurements to {} ({} with an occluder in view, {} over blank floor)",
        s.n,
        args.out.display(),
        s.occluded,
        s.blank
    ));
    crate::out::note(format!(
        "RMS error (x, y, yaw): {} over all; {} over the {} clean frames",
        mm(s.rms),
        mm(s.rms_clean.0),
        s.rms_clean.1
    ));
    Ok(())
}
