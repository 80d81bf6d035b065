//! The covariance CSV (docs/guide.md, "Covariance CSV"): `frame,cov_0_0,cov_0_1,…,cov_{p-1}_{p-1}`
//! (the upper triangle, row-major), one row per frame. Columns after the
//! covariance are written by [`CovarianceWriter::with_extra`]: a sequence model's
//! carry-over A (`a_0_0,…,a_{p-1}_{p-1}`, row-major), which
//! [`read_covariances_with_carry_over`] reads, and `dice predict --guard`'s
//! `familiarity`, which the reader ignores.
//!
//! Also the shift CSV, `frame,d0,…,d{p-1}`: one vector per frame, in the units of
//! the errors, such as `dice simulate vo`'s robust-shift.csv ([`read_shifts`]).

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use dice_core::carry_over::carry_over_column_names;
use dice_core::covariance::{cov_column_names, dim_from_n_params, from_upper_triangle, upper_triangle};
use nalgebra::{DMatrix, DVector};

use dice_core::FileError;

/// Writes a covariance CSV row by row (streaming): the header on creation,
/// values in full `f64` precision.
pub struct CovarianceWriter<W: Write> {
    w: csv::Writer<W>,
    p: usize,
    n_extra: usize,
}

impl<W: Write> CovarianceWriter<W> {
    /// Starts the file with its header for p×p covariances.
    pub fn new(out: W, p: usize) -> csv::Result<Self> {
        Self::with_extra(out, p, &[])
    }

    /// Starts the file with its header for p×p covariances followed by `extra` columns.
    pub fn with_extra(out: W, p: usize, extra: &[&str]) -> csv::Result<Self> {
        let mut w = csv::Writer::from_writer(out);
        let mut header = vec!["frame".to_string()];
        header.extend(cov_column_names(p));
        header.extend(extra.iter().map(|e| e.to_string()));
        w.write_record(&header)?;
        Ok(Self { w, p, n_extra: extra.len() })
    }

    /// Writes one frame's covariance and its extra columns' values.
    pub fn write(&mut self, frame: &str, r: &DMatrix<f64>, extra: &[f64]) -> csv::Result<()> {
        assert_eq!(r.nrows(), self.p);
        assert_eq!(extra.len(), self.n_extra, "one value per extra column");
        let mut rec = vec![frame.to_string()];
        rec.extend(upper_triangle(r).iter().chain(extra).map(|v| format!("{v:e}")));
        self.w.write_record(&rec)
    }

    /// Flushes what is buffered.
    pub fn finish(mut self) -> csv::Result<()> {
        self.w.flush()?;
        Ok(())
    }
}

/// One row of a covariance CSV: R, and a sequence model's carry-over A where the file
/// has its columns.
pub type CovarianceRow = (DMatrix<f64>, Option<DMatrix<f64>>);

/// Reads a covariance CSV into frame → covariance, checking every matrix is
/// positive definite. p is taken from the header; a carry-over is not read.
pub fn read_covariances(path: &Path) -> Result<(usize, HashMap<String, DMatrix<f64>>), FileError> {
    let (p, rows) = read_covariances_with_carry_over(path)?;
    Ok((p, rows.into_iter().map(|(frame, (r, _))| (frame, r)).collect()))
}

/// Reads a covariance CSV into frame → (R, A): A where the file has a sequence model's
/// a_j_k columns (R is then the covariance of e_i − A e_{i−1}), each with its
/// spectral radius below 1 (a stable carry-over, whose run has a stationary
/// covariance); None where it has none. Every R is checked positive definite.
pub fn read_covariances_with_carry_over(path: &Path) -> Result<(usize, HashMap<String, CovarianceRow>), FileError> {
    let has_carry_over = std::cell::Cell::new(false);
    let (p, rows) = read_rows(
        path,
        |headers| {
            let q = headers.iter().skip(1).take_while(|h| h.starts_with("cov_")).count();
            let p = dim_from_n_params(q)
                .filter(|&p| p <= 6)
                .ok_or_else(|| format!("{q} covariance columns; expected p(p+1)/2 for some p from 1 to 6"))?;
            for (k, name) in cov_column_names(p).iter().enumerate() {
                if &headers[k + 1] != name {
                    return Err(format!("column {} is `{}`, expected `{name}`", k + 2, &headers[k + 1]));
                }
            }
            // After them only what `dice predict` writes beside R: a carry-over model's A
            // (a_j_k), then the guard's familiarity.
            let mut after: Vec<String> = headers.iter().skip(q + 1).map(str::to_string).collect();
            let a = carry_over_column_names(p);
            if after.starts_with(&a) {
                after.drain(..a.len());
                has_carry_over.set(true);
            }
            if let Some((k, extra)) = after.iter().enumerate().find(|(_, h)| *h != "familiarity") {
                return Err(format!(
                    "column {} is `{extra}`, which dice does not know: after the covariance columns only \
                     a carry-over's a_j_k and `familiarity` (dice predict --guard) may follow",
                    headers.len() - after.len() + k + 1
                ));
            }
            Ok(p)
        },
        |record, p| {
            let upper = cov_column_names(p)
                .iter()
                .enumerate()
                .map(|(k, name)| crate::dataset::parse_in_range(&record[k + 1], &format!("column `{name}`")))
                .collect::<Result<Vec<_>, _>>()?;
            let r = from_upper_triangle(&upper, p);
            if r.clone().cholesky().is_none() {
                return Err("the covariance is not positive definite".into());
            }
            if !has_carry_over.get() {
                return Ok((r, None));
            }
            let q = upper.len();
            let a = carry_over_column_names(p)
                .iter()
                .enumerate()
                .map(|(k, name)| crate::dataset::parse_in_range(&record[q + 1 + k], &format!("column `{name}`")))
                .collect::<Result<Vec<_>, _>>()?;
            let a = DMatrix::from_row_slice(p, p, &a);
            let moduli: Vec<f64> = a.complex_eigenvalues().iter().map(|l| l.norm()).collect();
            let radius = moduli.iter().copied().fold(0.0, f64::max);
            if radius >= 1.0 || moduli.iter().any(|m| m.is_nan()) {
                return Err(format!(
                    "the carry-over A (the a_j_k columns) has spectral radius {radius:.4}: a stable one is below 1"
                ));
            }
            Ok((r, Some(a)))
        },
    )?;
    Ok((p, rows))
}

/// Reads a shift CSV, `frame,d0,…,d{p-1}`, into frame → vector. p is taken from the
/// header.
pub fn read_shifts(path: &Path) -> Result<(usize, HashMap<String, DVector<f64>>), FileError> {
    read_rows(
        path,
        |headers| {
            let p = headers.len() - 1;
            for k in 0..p {
                if headers[k + 1] != format!("d{k}") {
                    return Err(format!("column {} is `{}`, expected `d{k}`", k + 2, &headers[k + 1]));
                }
            }
            if p == 0 {
                return Err("no shift columns: expected frame,d0,…,d{p-1}".into());
            }
            Ok(p)
        },
        |record, p| {
            let d = (0..p)
                .map(|k| crate::dataset::parse_in_range(&record[k + 1], &format!("column `d{k}`")))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(DVector::from_vec(d))
        },
    )
}

/// The rows of a per-frame CSV whose first column is `frame`, by frame: `dimension`
/// checks the header and gives p, `parse` reads one row's value. Errors name the file,
/// and the line where there is one; a frame may appear once.
fn read_rows<T>(
    path: &Path,
    dimension: impl FnOnce(&csv::StringRecord) -> Result<usize, String>,
    parse: impl Fn(&csv::StringRecord, usize) -> Result<T, String>,
) -> Result<(usize, HashMap<String, T>), FileError> {
    let text = crate::dataset::CsvText::read(path)?;
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(&text.bytes[..]);
    let file_err = |m: String| FileError::File(path.to_path_buf(), m);
    let headers = reader.headers().map_err(|e| file_err(format!("cannot read the header row: {e}")))?.clone();
    if headers.get(0) != Some("frame") {
        return Err(file_err("the first column must be `frame`".into()));
    }
    let p = dimension(&headers).map_err(file_err)?;
    let mut out = HashMap::new();
    for record in reader.records() {
        let record = record.map_err(|e| FileError::Line {
            path: path.to_path_buf(),
            line: text.line(e.position()),
            message: format!("not a valid CSV row: {e}"),
        })?;
        let line = text.line(record.position());
        let line_err = |message: String| FileError::Line { path: path.to_path_buf(), line, message };
        let value = parse(&record, p).map_err(line_err)?;
        if out.insert(record[0].to_string(), value).is_some() {
            return Err(line_err(format!("frame `{}` appears twice", &record[0])));
        }
    }
    Ok((p, out))
}

/// Looks up the row of each of `frames` in a per-frame CSV (covariances or shifts) read
/// into `map`.
pub fn match_frames<T: Clone>(path: &Path, map: &HashMap<String, T>, frames: &[String]) -> Result<Vec<T>, FileError> {
    frames
        .iter()
        .map(|f| {
            map.get(f)
                .cloned()
                .ok_or_else(|| FileError::File(path.to_path_buf(), format!("no row for frame `{f}` of the dataset")))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shift_csv_reads_back_and_names_the_bad_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("robust-shift.csv");
        std::fs::write(&path, "frame,d0,d1\na.png,1e-3,-2.5e-4\nb.png,0,3\n").unwrap();
        let (p, map) = read_shifts(&path).unwrap();
        assert_eq!(p, 2);
        assert_eq!(map["a.png"].as_slice(), &[1e-3, -2.5e-4]);
        assert_eq!(map["b.png"].as_slice(), &[0.0, 3.0]);
        std::fs::write(&path, "frame,d0,d1\na.png,1e-3,-2.5e-4\nb.png,x,3\n").unwrap();
        let err = read_shifts(&path).unwrap_err().to_string();
        assert!(err.contains("robust-shift.csv") && err.contains("line 3") && err.contains("`d0`"), "{err}");
        std::fs::write(&path, "frame,d1\na.png,1\n").unwrap();
        let err = read_shifts(&path).unwrap_err().to_string();
        assert!(err.contains("expected `d0`"), "{err}");
        std::fs::write(&path, "frame,d0\na.png,1\na.png,2\n").unwrap();
        assert!(read_shifts(&path).unwrap_err().to_string().contains("appears twice"));
    }

    #[test]
    fn write_then_read_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.csv");
        let r = DMatrix::from_row_slice(2, 2, &[0.1234567890123, -0.01, -0.01, 3e-7 + 0.01]);
        let mut buf = Vec::new();
        let mut w = CovarianceWriter::with_extra(&mut buf, 2, &["familiarity"]).unwrap();
        w.write("a/b.png", &r, &[0.5]).unwrap();
        w.finish().unwrap();
        std::fs::write(&path, &buf).unwrap();
        assert!(String::from_utf8_lossy(&buf).starts_with("frame,cov_0_0,cov_0_1,cov_1_1,familiarity\n"));
        let (p, map) = read_covariances(&path).unwrap();
        assert_eq!(p, 2);
        assert_eq!(map["a/b.png"], r);
    }

    #[test]
    fn bad_rows_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.csv");
        std::fs::write(&path, "frame,cov_0_0\na,1\nb,-2\n").unwrap();
        let msg = read_covariances(&path).unwrap_err().to_string();
        assert!(msg.contains("line 3") && msg.contains("not positive definite"), "{msg}");
        std::fs::write(&path, "frame,cov_0_0,cov_0_1\n").unwrap();
        assert!(read_covariances(&path).unwrap_err().to_string().contains("p(p+1)/2"));
        std::fs::write(&path, "frame,cov_0_0,extra\na,1,1\n").unwrap();
        let msg = read_covariances(&path).unwrap_err().to_string();
        assert!(msg.contains("column 3 is `extra`, which dice does not know"), "{msg}");
        std::fs::write(&path, "frame,cov_0_0,familiarity\na,1,0.5\n").unwrap();
        assert_eq!(read_covariances(&path).unwrap().1["a"][(0, 0)], 1.0);
    }

    #[test]
    fn a_carry_over_reads_back_and_an_unstable_one_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.csv");
        let r = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        // Spectral radius of [[0.5, 0.3], [-0.2, 0.9]]: the roots of λ² − 1.4λ + 0.51, 0.7 ± 0.141i, |λ| = √0.51 ≈ 0.714.
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.3, -0.2, 0.9]);
        let mut buf = Vec::new();
        let names = carry_over_column_names(2);
        let extra: Vec<&str> = names.iter().map(String::as_str).chain(["familiarity"]).collect();
        let mut w = CovarianceWriter::with_extra(&mut buf, 2, &extra).unwrap();
        w.write("x.png", &r, &[0.5, 0.3, -0.2, 0.9, 0.25]).unwrap();
        w.write("y.png", &r, &[0.0; 5]).unwrap();
        w.finish().unwrap();
        std::fs::write(&path, &buf).unwrap();
        let (p, rows) = read_covariances_with_carry_over(&path).unwrap();
        assert_eq!(p, 2);
        assert_eq!(rows["x.png"], (r.clone(), Some(a)));
        assert_eq!(rows["y.png"].1, Some(DMatrix::zeros(2, 2)));
        assert_eq!(read_covariances(&path).unwrap().1["x.png"], r);
        // [[1.2, 0], [0, 0.1]] has eigenvalue 1.2 although its second row is small.
        std::fs::write(
            &path,
            "frame,cov_0_0,cov_0_1,cov_1_1,a_0_0,a_0_1,a_1_0,a_1_1
x,1,0,1,0,0,0,0
y,1,0,1,1.2,0,0,0.1
",
        )
        .unwrap();
        let msg = read_covariances_with_carry_over(&path).unwrap_err().to_string();
        assert!(msg.contains("line 3") && msg.contains("spectral radius 1.2000"), "{msg}");
        // Without the columns there is no carry-over.
        std::fs::write(
            &path,
            "frame,cov_0_0
x,1
",
        )
        .unwrap();
        assert_eq!(read_covariances_with_carry_over(&path).unwrap().1["x"].1, None);
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config::with_cases(
            std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(16000)
        ))]
        #[test]
        fn reader_never_panics(lines in proptest::collection::vec("[-0-9.eE,a-z_/\"]{0,50}", 0..10)) {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("c.csv");
            std::fs::write(&path, lines.join("\n")).unwrap();
            let _ = read_covariances(&path);
        }
    }
}
