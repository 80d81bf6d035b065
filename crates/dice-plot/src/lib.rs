//! `dice-plot` owns the figures: PNGs drawn with plotters and a bundled font
//! (DejaVu Sans, Bitstream Vera licence, `assets/`), so they render the same on
//! a machine without fonts installed.
//!
//! - [`trace_vs_error`]: predicted tr(R) against ‖e‖² per sample, in order (the paper's Fig. 5/6);
//! - [`nees_histogram`]: the histogram of eᵀR⁻¹e against the χ²_p density it should follow;
//! - [`ellipses`]: 1-σ covariance ellipses at sample positions, p = 2 (Fig. 1/3/4);
//! - [`training_curves`]: NLL and KLD per epoch from `metrics.csv` (Fig. 3);
//! - [`trajectories`]: loop-closed trajectories over the ground truth (Fig. 7);
//! - [`evaluation_figures`]: the first three for a data set and several methods at once.

use std::path::{Path, PathBuf};
use std::sync::Once;

use dice_core::covariance::log_likelihood_and_mahalanobis;
use image::ImageEncoder;
use nalgebra::DMatrix;
use plotters::prelude::*;
use statrs::distribution::{ChiSquared, Continuous};

/// What can go wrong drawing.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot draw the figure: {message}", .path.display())]
pub struct PlotError {
    /// The figure's file.
    pub path: PathBuf,
    /// Why.
    pub message: String,
}

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const SIZE: (u32, u32) = (1000, 600);
/// One colour per series, in order (dice, then the baselines): twelve, so that a figure of
/// every method `score-loops.sh` scores (eleven beside the ground truth) repeats none.
const PALETTE: [RGBColor; 12] = [
    RED,
    BLUE,
    RGBColor(0, 150, 0),
    MAGENTA,
    RGBColor(230, 140, 0),
    CYAN,
    RGBColor(120, 40, 160),
    RGBColor(140, 80, 20),
    RGBColor(0, 120, 120),
    RGBColor(128, 128, 0),
    RGBColor(240, 120, 180),
    RGBColor(0, 0, 120),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        assert!(
            plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok(),
            "the bundled font is valid"
        );
    });
}

fn err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError { path: path.to_path_buf(), message }
}

/// Runs `draw` on a fresh figure and saves it as a PNG at `path`.
fn png(
    path: &Path,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), PlotError> {
    png_sized(path, SIZE, draw)
}

fn png_sized(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), PlotError> {
    register_font();
    // Drawn in memory, encoded, then written atomically (dice_core::atomic): a failed
    // figure leaves the previous file, and a link, device or folder is treated as any output.
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path)(e.to_string()))?;
        draw(&root).map_err(err(path))?;
        root.present().map_err(|e| err(path)(e.to_string()))?;
    }
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(&rgb, size.0, size.1, image::ExtendedColorType::Rgb8)
        .map_err(|e| err(path)(e.to_string()))?;
    dice_core::atomic::write_atomic(path, &bytes).map_err(|e| err(path)(e.to_string()))
}

/// A chart with the figures' common caption, margins and label areas.
fn chart_on<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    size: u32,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(area);
    b.caption(caption, ("sans-serif", size)).margin(15).x_label_area_size(45).y_label_area_size(75);
    b
}

/// The axes, grid and axis titles of `chart`, in the figures' style.
fn draw_mesh<'a, DB, X, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<X, Y>>,
    x_desc: impl Into<String>,
    y_desc: impl Into<String>,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    X: Ranged + plotters::coord::ranged1d::ValueFormatter<X::ValueType>,
    Y: Ranged + plotters::coord::ranged1d::ValueFormatter<Y::ValueType>,
{
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())
}

/// The legend box, the same on every figure.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(|e| e.to_string())
}

/// Whether a value can be placed on an axis: finite, and small enough that the
/// axis's span (and plotters' tick arithmetic) stays finite.
fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() < 1e150
}

/// The smallest and largest [`plottable`] values; an error when there is none (an
/// empty or infinite range would leave plotters searching for ticks forever).
fn range_of(values: impl Iterator<Item = f64>) -> Result<(f64, f64), String> {
    let (lo, hi) = values.filter(|&v| plottable(v)).fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi { Err("no finite values to plot".into()) } else { Ok((lo, hi)) }
}

/// Predicted trace of each method and the squared error norm, per sample in data order,
/// on a log scale.
pub fn trace_vs_error(path: &Path, methods: &[(String, Vec<f64>)], err_sq: &[f64]) -> Result<(), PlotError> {
    png(path, |root| {
        let floor = 1e-300;
        let all = methods.iter().flat_map(|m| m.1.iter().copied()).chain(err_sq.iter().copied()).filter(|v| *v > floor);
        let (lo, hi) = range_of(all)?;
        let (lo, hi) = (lo.max(hi * 1e-8), hi * 2.0);
        let mut chart = chart_on(root, "Predicted covariance trace and squared error per sample", 26)
            .build_cartesian_2d(0..err_sq.len(), (lo..hi).log_scale())
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("sample (data order)")
            .y_desc("tr(R) and |e|² (data units²)")
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(
                err_sq.iter().enumerate().map(|(i, &v)| Circle::new((i, v.max(lo)), 2, BLACK.mix(0.5).filled())),
            )
            .map_err(|e| e.to_string())?
            .label("|e|²")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, BLACK.filled()));
        for (k, (name, trace)) in methods.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(
                    trace.iter().enumerate().map(|(i, &v)| (i, v.max(lo))),
                    colour.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(format!("tr(R), {name}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        draw_legend(&mut chart)
    })
}

/// The density histogram of a method's NEES values eᵀR⁻¹e against the χ²_p density.
pub fn nees_histogram(path: &Path, method: &str, nees: &[f64], p: usize) -> Result<(), PlotError> {
    let chi2 = ChiSquared::new(p as f64).map_err(|e| err(path)(e.to_string()))?;
    png(path, |root| {
        // Up to the 99.5 % point of χ²_p, or the data's 99th percentile if larger.
        let mut sorted: Vec<f64> = nees.iter().copied().filter(|v| v.is_finite()).collect();
        sorted.sort_by(f64::total_cmp);
        let q99 = sorted.get(sorted.len() * 99 / 100).copied().unwrap_or(1.0);
        let top = (statrs::distribution::ContinuousCDF::inverse_cdf(&chi2, 0.995)).max(q99);
        let bins = 40;
        let width = top / bins as f64;
        let mut counts = vec![0usize; bins];
        for &v in &sorted {
            if v < top {
                counts[(v / width) as usize] += 1;
            }
        }
        let density: Vec<f64> = counts.iter().map(|&c| c as f64 / (sorted.len().max(1) as f64 * width)).collect();
        let curve: Vec<(f64, f64)> = (1..=400)
            .map(|i| {
                let x = top * i as f64 / 400.0;
                (x, chi2.pdf(x))
            })
            .collect();
        let ymax =
            density.iter().copied().chain(curve.iter().map(|c| c.1).filter(|v| v.is_finite())).fold(0.0, f64::max)
                * 1.1;
        let mut chart = chart_on(root, &format!("NEES of {method} against the chi-squared density, p = {p}"), 26)
            .build_cartesian_2d(0.0..top, 0.0..ymax.max(1e-9))
            .map_err(|e| e.to_string())?;
        draw_mesh(&mut chart, "eᵀR⁻¹e", "density")?;
        chart
            .draw_series(density.iter().enumerate().map(|(b, &d)| {
                Rectangle::new([(b as f64 * width, 0.0), ((b + 1) as f64 * width, d)], BLUE.mix(0.4).filled())
            }))
            .map_err(|e| e.to_string())?
            .label(format!("{method} ({} samples)", sorted.len()))
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], BLUE.mix(0.4).filled()));
        chart
            .draw_series(LineSeries::new(
                curve.into_iter().filter(|c| c.1.is_finite() && c.1 <= ymax),
                RED.stroke_width(3),
            ))
            .map_err(|e| e.to_string())?
            .label(format!("chi-squared density, {p} degrees of freedom"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(3)));
        draw_legend(&mut chart)
    })
}

/// Points of the 1-σ ellipse {x : xᵀR⁻¹x = 1} of a 2×2 covariance, scaled by `scale`, around `c`.
pub fn ellipse_points(r: &DMatrix<f64>, c: (f64, f64), scale: f64) -> Vec<(f64, f64)> {
    let eig = r.clone().symmetric_eigen();
    let (v, l) = (eig.eigenvectors, eig.eigenvalues);
    (0..=72)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / 72.0;
            let (a, b) = (l[0].max(0.0).sqrt() * t.cos(), l[1].max(0.0).sqrt() * t.sin());
            (c.0 + scale * (v[(0, 0)] * a + v[(0, 1)] * b), c.1 + scale * (v[(1, 0)] * a + v[(1, 1)] * b))
        })
        .collect()
}

/// One sample for [`ellipses`]: where it is, and each method's covariance there.
pub struct EllipseSample {
    /// Position (data units, e.g. metres).
    pub center: (f64, f64),
    /// (method, covariance), drawn in palette order.
    pub covs: Vec<(String, DMatrix<f64>)>,
}

/// A labelled polyline: a name and its points.
type NamedCurve = (String, Vec<(f64, f64)>);

/// 1-σ ellipses of 2×2 covariances at sample positions, enlarged by `scale` for
/// visibility (as the paper's figures do).
pub fn ellipses(path: &Path, samples: &[EllipseSample], scale: f64) -> Result<(), PlotError> {
    png(path, |root| {
        let pts: Vec<Vec<NamedCurve>> = samples
            .iter()
            .map(|s| s.covs.iter().map(|(n, r)| (n.clone(), ellipse_points(r, s.center, scale))).collect())
            .collect();
        let (x0, x1) = range_of(pts.iter().flatten().flat_map(|e| e.1.iter().map(|p| p.0)))?;
        let (y0, y1) = range_of(pts.iter().flatten().flat_map(|e| e.1.iter().map(|p| p.1)))?;
        let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1e-12);
        let mut chart = chart_on(root, &format!("1-sigma covariance ellipses, enlarged {scale}x"), 26)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), (y0 - pad)..(y1 + pad))
            .map_err(|e| e.to_string())?;
        draw_mesh(&mut chart, "x (data units)", "y (data units)")?;
        let names: Vec<String> =
            samples.first().map(|s| s.covs.iter().map(|c| c.0.clone()).collect()).unwrap_or_default();
        for (k, name) in names.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            let series: Vec<Vec<(f64, f64)>> = pts.iter().filter_map(|s| s.get(k).map(|e| e.1.clone())).collect();
            chart
                .draw_series(series.into_iter().map(|p| PathElement::new(p, colour.stroke_width(2))))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        chart
            .draw_series(samples.iter().map(|s| Circle::new(s.center, 3, BLACK.filled())))
            .map_err(|e| e.to_string())?;
        draw_legend(&mut chart)
    })
}

/// One epoch of a training curve.
pub struct EpochPoint {
    /// 1-based epoch.
    pub epoch: usize,
    /// Training NLL.
    pub train_nll: f64,
    /// Validation NLL.
    pub val_nll: Option<f64>,
    /// Validation KLD.
    pub val_kld: Option<f64>,
}

/// NLL (training and validation) per epoch, and validation KLD where known, side by side.
pub fn training_curves(path: &Path, rows: &[EpochPoint]) -> Result<(), PlotError> {
    png(path, |root| {
        let has_kld = rows.iter().any(|r| r.val_kld.is_some_and(plottable));
        let panels = if has_kld { root.split_evenly((1, 2)) } else { vec![root.clone()] };
        let last = rows.last().map_or(1, |r| r.epoch);
        let (lo, hi) = range_of(rows.iter().flat_map(|r| std::iter::once(r.train_nll).chain(r.val_nll)))?;
        let pad = 0.05 * (hi - lo).max(1e-9);
        let mut chart = chart_on(&panels[0], "Negative log-likelihood per epoch", 22)
            .build_cartesian_2d(1..last.max(2), (lo - pad)..(hi + pad))
            .map_err(|e| e.to_string())?;
        draw_mesh(&mut chart, "epoch", "NLL (nats per sample)")?;
        chart
            .draw_series(LineSeries::new(
                rows.iter().filter(|r| plottable(r.train_nll)).map(|r| (r.epoch, r.train_nll)),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label("training")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(
                rows.iter().filter_map(|r| Some((r.epoch, r.val_nll.filter(|&v| plottable(v))?))),
                RED.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label("validation")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        draw_legend(&mut chart)?;
        if has_kld {
            let (_, khi) = range_of(rows.iter().filter_map(|r| r.val_kld))?;
            let mut chart = chart_on(&panels[1], "Validation KL divergence per epoch", 22)
                .build_cartesian_2d(1..last.max(2), 0.0..khi * 1.05)
                .map_err(|e| e.to_string())?;
            draw_mesh(&mut chart, "epoch", "KLD (nats)")?;
            chart
                .draw_series(LineSeries::new(
                    rows.iter().filter_map(|r| Some((r.epoch, r.val_kld.filter(|&v| plottable(v))?))),
                    RGBColor(0, 150, 0).stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label("validation KLD")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(0, 150, 0).stroke_width(2)));
            draw_legend(&mut chart)?;
        }
        Ok(())
    })
}

/// Planar trajectories (x, y in metres) over the ground truth, drawn black, on
/// equal axes; the series in palette order (Fig. 7).
pub fn trajectories(
    path: &Path,
    title: &str,
    truth: &[(f64, f64)],
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    png_sized(path, (900, 900), |root| {
        let all = || truth.iter().chain(series.iter().flat_map(|s| s.1.iter()));
        let (x0, x1) = range_of(all().map(|p| p.0))?;
        let (y0, y1) = range_of(all().map(|p| p.1))?;
        // Equal scales: both axes span the larger extent, padded.
        let half = 0.55 * (x1 - x0).max(y1 - y0).max(1e-9);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let mut chart = chart_on(root, title, 24)
            .build_cartesian_2d((cx - half)..(cx + half), (cy - half)..(cy + half))
            .map_err(|e| e.to_string())?;
        draw_mesh(&mut chart, "x (m)", "y (m)")?;
        chart
            .draw_series(LineSeries::new(truth.iter().copied(), BLACK.stroke_width(3)))
            .map_err(|e| e.to_string())?
            .label("ground truth")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
        for (k, (name, points)) in series.iter().enumerate() {
            let colour = PALETTE[k % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        draw_legend(&mut chart)
    })
}

/// The figures of `dice eval --plots DIR` for the errors e_i (and, for p = 2, the
/// samples' positions where known) and each method's covariances R_i: `trace.png`,
/// `nees-METHOD.png` for each method, and `ellipses.png` for p = 2.
pub fn evaluation_figures(
    dir: &Path,
    errors: &[Vec<f64>],
    positions: &[Option<(f64, f64)>],
    methods: &[(String, Vec<DMatrix<f64>>)],
    truth: Option<&[DMatrix<f64>]>,
) -> Result<(), PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError { path: dir.to_path_buf(), message: e.to_string() })?;
    let p = errors.first().map_or(0, Vec::len);
    let err_sq: Vec<f64> = errors.iter().map(|e| e.iter().map(|e| e * e).sum()).collect();
    let traces: Vec<(String, Vec<f64>)> =
        methods.iter().map(|(n, c)| (n.clone(), c.iter().map(|r| r.trace()).collect())).collect();
    trace_vs_error(&dir.join("trace.png"), &traces, &err_sq)?;
    for (name, covs) in methods {
        let nees: Vec<f64> = errors
            .iter()
            .zip(covs)
            .map(|(e, r)| log_likelihood_and_mahalanobis(e, r).map_or(f64::NAN, |v| v.1))
            .collect();
        nees_histogram(&dir.join(format!("nees-{}.png", slug(name))), name, &nees, p)?;
    }
    if p == 2 {
        let picks: Vec<usize> = (0..12.min(errors.len())).map(|k| k * errors.len() / 12.min(errors.len())).collect();
        let mut named: Vec<(String, &[DMatrix<f64>])> =
            methods.iter().map(|(n, c)| (n.clone(), c.as_slice())).collect();
        if let Some(t) = truth.filter(|_| !methods.iter().any(|m| m.0 == "oracle")) {
            named.push(("true".into(), t));
        }
        let sigma = picks.iter().flat_map(|&i| named.iter().map(move |(_, c)| c[i].trace().sqrt())).fold(0.0, f64::max);
        // Positions from the data's x, y columns; otherwise a 4-wide grid.
        let centers: Vec<(f64, f64)> = picks
            .iter()
            .enumerate()
            .map(|(k, &i)| positions[i].unwrap_or(((k % 4) as f64 * 4.0 * sigma, (k / 4) as f64 * 4.0 * sigma)))
            .collect();
        let (x0, x1) = centers.iter().fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c.0), a.1.max(c.0)));
        let (y0, y1) = centers.iter().fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c.1), a.1.max(c.1)));
        let extent = (x1 - x0).max(y1 - y0);
        // Enlarge so that the largest ellipse spans about 6 % of the picture.
        let scale = if extent > 0.0 && sigma > 0.0 { (0.06 * extent / sigma).max(1.0).round() } else { 1.0 };
        let samples: Vec<EllipseSample> = picks
            .iter()
            .zip(&centers)
            .map(|(&i, &center)| EllipseSample {
                center,
                covs: named.iter().map(|(n, c)| (n.clone(), c[i].clone())).collect(),
            })
            .collect();
        ellipses(&dir.join("ellipses.png"), &samples, scale)?;
    }
    Ok(())
}

/// A file-name-safe form of a method name.
fn slug(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_curves_with_nan_infinite_or_huge_values_end() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.png");
        let point = |epoch, train_nll, val_nll, val_kld| EpochPoint { epoch, train_nll, val_nll, val_kld };
        // Each of these once sent plotters' tick search into an endless loop.
        let cases = [
            vec![point(1, f64::NAN, Some(f64::NEG_INFINITY), None), point(2, f64::NAN, Some(f64::NAN), None)],
            vec![point(1, 1e308, Some(-1e308), Some(f64::INFINITY)), point(2, 1.0, Some(1.0), Some(f64::NAN))],
            vec![point(1, -3.0, Some(f64::NAN), Some(0.5)), point(2, -4.0, None, Some(1e300))],
        ];
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let results: Vec<bool> = cases.iter().map(|rows| training_curves(&path, rows).is_ok()).collect();
            tx.send(results).unwrap();
        });
        let results = rx.recv_timeout(std::time::Duration::from_secs(60)).expect("training_curves returned");
        // No finite NLL at all is an error; otherwise the plottable points are drawn.
        assert_eq!(results, [false, true, true]);
    }

    #[test]
    fn ellipse_of_a_diagonal_covariance_has_its_standard_deviations_as_axes() {
        let r = DMatrix::from_row_slice(2, 2, &[4.0, 0.0, 0.0, 1.0]);
        let pts = ellipse_points(&r, (1.0, 2.0), 1.0);
        let max_dx = pts.iter().map(|p| (p.0 - 1.0).abs()).fold(0.0, f64::max);
        let max_dy = pts.iter().map(|p| (p.1 - 2.0).abs()).fold(0.0, f64::max);
        assert!((max_dx - 2.0).abs() < 1e-9 && (max_dy - 1.0).abs() < 1e-9, "{max_dx} {max_dy}");
        // Every point satisfies xᵀR⁻¹x = 1.
        for p in pts {
            let (x, y) = (p.0 - 1.0, p.1 - 2.0);
            assert!((x * x / 4.0 + y * y - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn figures_are_pngs_of_the_right_size() {
        let dir = tempfile::tempdir().unwrap();
        let r = DMatrix::from_row_slice(2, 2, &[1.0, 0.3, 0.3, 0.5]);
        let trace = dir.path().join("t.png");
        trace_vs_error(
            &trace,
            &[("dice".into(), vec![1.0, 2.0, 0.5]), ("constant".into(), vec![1.0; 3])],
            &[0.5, 3.0, 0.1],
        )
        .unwrap();
        let nees = dir.path().join("n.png");
        nees_histogram(&nees, "dice", &[0.5, 1.0, 2.0, 3.5, 0.2], 2).unwrap();
        let ell = dir.path().join("e.png");
        ellipses(
            &ell,
            &[EllipseSample { center: (0.0, 0.0), covs: vec![("dice".into(), r.clone()), ("true".into(), r)] }],
            2.0,
        )
        .unwrap();
        let curves = dir.path().join("c.png");
        let rows: Vec<EpochPoint> = (1..5)
            .map(|e| EpochPoint {
                epoch: e,
                train_nll: -(e as f64),
                val_nll: Some(-(e as f64) + 0.1),
                val_kld: Some(1.0 / e as f64),
            })
            .collect();
        training_curves(&curves, &rows).unwrap();
        for p in [trace, nees, ell, curves] {
            let img = image::open(&p).unwrap();
            assert_eq!((img.width(), img.height()), SIZE);
            // Not blank: text and lines put dark pixels on the white page.
            let dark = img.to_luma8().pixels().filter(|px| px.0[0] < 100).count();
            assert!(dark > 1000, "{}: {dark} dark pixels", p.display());
        }
    }
}
