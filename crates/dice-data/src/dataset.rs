//! Labelled datasets: a directory with `labels.csv` and the frames it names
//! (the file contract of docs/guide.md, "Data formats").
//!
//! `labels.csv` has a header row; `frame` (a path relative to the directory)
//! and `e0` … `e{p-1}` are required, `timestamp` and the true covariance's
//! upper triangle `cov_i_j` (i ≤ j) are optional, and so are `x` and `y` (a
//! position, used only to place figures) and `previous` (the frame the
//! measured motion starts from, for networks that read the pair; without the
//! column, the row before's frame); other columns are ignored.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use dice_core::covariance::{cov_column_names, from_upper_triangle};
use nalgebra::DMatrix;

use crate::DataError;
use crate::FileError;

/// One labelled raw measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// The frame's path relative to the dataset directory.
    pub frame: PathBuf,
    /// The frame the measured motion starts from (the odometry's other image),
    /// relative to the dataset directory; `None` where there is none (the first
    /// frame of a sequence), and a pair-input network then sees `frame` twice.
    pub previous: Option<PathBuf>,
    /// The error e = z − z* (p components).
    pub error: Vec<f64>,
    /// Seconds, where given.
    pub timestamp: Option<f64>,
    /// The true covariance of the error, where known (simulation).
    pub true_cov: Option<DMatrix<f64>>,
    /// Where the sample was taken, from optional `x` and `y` columns (for figures only).
    pub position: Option<(f64, f64)>,
    /// The line of the file this sample came from (for error messages); 0 for none.
    pub line: u64,
}

impl Sample {
    /// The sample of `frame` (whose motion starts at `previous`) without error or annotations, for prediction.
    pub fn unlabelled(frame: PathBuf, previous: Option<PathBuf>) -> Self {
        Sample { frame, previous, error: Vec::new(), timestamp: None, true_cov: None, position: None, line: 0 }
    }
}

/// A set of labelled samples whose frames live under `root`.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The directory the frame paths are relative to.
    pub root: PathBuf,
    /// The file the samples were read from (`labels.csv`, or a TUM `rgb.txt`).
    pub source: PathBuf,
    /// Dimension of the errors.
    pub p: usize,
    /// The samples, in file order.
    pub samples: Vec<Sample>,
    /// How the camera sat for its planar labels, where the data set says: a sequence's
    /// (the read options' `mount`, or its format's default), a labels.csv's only as the
    /// read options state it; `None` where nothing says.
    pub mount: Option<crate::tum::CameraMount>,
    /// A sequence's frames: how many its frame list holds and how many of them were
    /// associated with a ground-truth and an estimated pose (each associated frame but
    /// the first ends a sample); `None` for a labels.csv or an image folder.
    pub association: Option<(usize, usize)>,
    /// A labels.csv without a `previous` column: each row is taken to follow the one
    /// above it (its motion to start at that row's frame), an assumption about the
    /// file's order that nothing in it confirms.
    pub previous_by_row_order: bool,
}

impl Dataset {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The name that matches sample `i`'s frame to a covariance CSV row: its path as written.
    pub fn frame_name(&self, i: usize) -> String {
        self.samples[i].frame.to_string_lossy().into_owned()
    }

    /// Each sample's error e = z − z*.
    pub fn errors(&self) -> Vec<Vec<f64>> {
        self.samples.iter().map(|s| s.error.clone()).collect()
    }

    /// Each sample's true covariance, where every sample has one.
    pub fn true_covariances(&self) -> Option<Vec<DMatrix<f64>>> {
        self.has_true_cov().then(|| self.samples.iter().map(|s| s.true_cov.clone().expect("checked")).collect())
    }

    /// Whether every sample has a true covariance.
    pub fn has_true_cov(&self) -> bool {
        !self.samples.is_empty() && self.samples.iter().all(|s| s.true_cov.is_some())
    }

    /// The frame's full path.
    pub fn frame_path(&self, i: usize) -> PathBuf {
        self.root.join(&self.samples[i].frame)
    }

    /// The full path of the frame the motion starts from (the frame itself where there is none).
    pub fn previous_path(&self, i: usize) -> PathBuf {
        self.root.join(self.samples[i].previous.as_ref().unwrap_or(&self.samples[i].frame))
    }

    /// Each sample's predecessor: i − 1 where sample i's motion starts at the frame
    /// sample i − 1's ends at (its `previous` is that one's frame), else none: a run of
    /// errors starts there (the sequence model's and `constant+ar1`'s runs).
    pub fn predecessors(&self) -> Vec<Option<usize>> {
        let s = &self.samples;
        (0..s.len()).map(|i| i.checked_sub(1).filter(|&j| s[i].previous.as_ref() == Some(&s[j].frame))).collect()
    }

    /// The samples at `indices`, as a dataset of their own.
    pub fn subset(&self, indices: &[usize]) -> Dataset {
        Dataset {
            root: self.root.clone(),
            source: self.source.clone(),
            p: self.p,
            samples: indices.iter().map(|&i| self.samples[i].clone()).collect(),
            mount: self.mount,
            association: self.association,
            previous_by_row_order: self.previous_by_row_order,
        }
    }
}

/// Every image file (png, jpg, jpeg) under `dir`, sorted by relative path, as a
/// dataset without errors (p = 0), for prediction. Symbolic links to folders are
/// not followed (as `find` and ripgrep do by default), so the walk cannot loop; a
/// file reached under two names (a link to an image beside it) is listed once,
/// under the first name in sorted order; an image name that is not a regular
/// file (a FIFO, a device) is refused by name before it is opened.
pub fn image_folder(dir: &Path) -> Result<Dataset, DataError> {
    use std::os::unix::fs::MetadataExt;
    fn walk(root: &Path, dir: &Path, out: &mut Vec<(PathBuf, (u64, u64))>) -> Result<(), DataError> {
        let io = |e| DataError::from(FileError::Io(dir.to_path_buf(), e));
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let entry = entry.map_err(io)?;
            let path = entry.path();
            if entry.file_type().map_err(io)?.is_dir() {
                walk(root, &path, out)?;
                continue;
            }
            let is_image = path
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"));
            if !is_image {
                continue;
            }
            // Follows a link to a file; a link to nothing or to a folder is not an image.
            let Ok(meta) = std::fs::metadata(&path) else { continue };
            if meta.is_dir() {
                continue;
            }
            if !meta.is_file() {
                return Err(FileError::File(path, "is not a regular file (a FIFO, socket or device)".into()).into());
            }
            out.push((path.strip_prefix(root).expect("under root").to_path_buf(), (meta.dev(), meta.ino())));
        }
        Ok(())
    }
    let mut found = Vec::new();
    walk(dir, dir, &mut found)?;
    found.sort();
    let mut seen = std::collections::HashSet::new();
    let frames: Vec<PathBuf> = found.into_iter().filter(|(_, id)| seen.insert(*id)).map(|(path, _)| path).collect();
    if frames.is_empty() {
        return Err(FileError::File(dir.to_path_buf(), "no png or jpeg images in this folder".into()).into());
    }
    let previous = std::iter::once(None).chain(frames.iter().cloned().map(Some));
    let samples =
        frames.iter().zip(previous).map(|(frame, previous)| Sample::unlabelled(frame.clone(), previous)).collect();
    Ok(Dataset {
        root: dir.to_path_buf(),
        source: dir.to_path_buf(),
        p: 0,
        samples,
        mount: None,
        association: None,
        previous_by_row_order: false,
    })
}

/// Checks that `frame` stays inside the dataset directory: relative, without `..`.
pub fn check_relative_path(frame: &str) -> Result<PathBuf, String> {
    if frame.is_empty() {
        return Err("the frame path is empty".into());
    }
    let path = PathBuf::from(frame);
    for c in path.components() {
        match c {
            Component::Normal(_) | Component::CurDir => {}
            Component::ParentDir => {
                return Err(format!("frame path `{frame}` leaves the dataset directory (it contains `..`)"));
            }
            Component::RootDir | Component::Prefix(_) => {
                return Err(format!("frame path `{frame}` is absolute; it must be relative to the dataset directory"));
            }
        }
    }
    Ok(path)
}

/// Parses a finite number, or says what was found.
/// A CSV file's bytes with the line on which each record starts: the csv crate's
/// own line count is one short on files with CRLF line endings, so the line an
/// error names is counted here, from the `\n`s before the record.
pub(crate) struct CsvText {
    /// The file's bytes.
    pub bytes: Vec<u8>,
    newlines: Vec<u64>,
}

impl CsvText {
    /// Reads the regular file `path`.
    pub fn read(path: &Path) -> Result<Self, FileError> {
        let bytes = dice_core::read_regular(path)?;
        let newlines = bytes.iter().enumerate().filter(|(_, b)| **b == b'\n').map(|(i, _)| i as u64).collect();
        Ok(Self { bytes, newlines })
    }

    /// The 1-based line of the record at `position` (0 for none). After a CRLF the
    /// csv crate places the next record at the line feed; line ends are skipped first.
    pub fn line(&self, position: Option<&csv::Position>) -> u64 {
        position.map_or(0, |p| {
            let start = self.bytes[(p.byte() as usize).min(self.bytes.len())..]
                .iter()
                .position(|b| !matches!(b, b'\r' | b'\n'))
                .map_or(self.bytes.len(), |k| k + p.byte() as usize);
            1 + self.newlines.partition_point(|&n| n < start as u64) as u64
        })
    }
}

/// Largest magnitude of an error or covariance value, and the smallest non-zero
/// one: past them a square, a product of two or a 6×6 determinant leaves f64's
/// range (about 1e±308), and a score would be ±∞ or NaN.
pub(crate) const MAGNITUDE: (f64, f64) = (1e-100, 1e100);

/// [`parse_finite`], and within [`MAGNITUDE`] (or zero): a value whose square would
/// overflow or underflow f64 is refused, naming `what`, rather than scored as ∞ or NaN.
pub(crate) fn parse_in_range(text: &str, what: &str) -> Result<f64, String> {
    let v = parse_finite(text, what)?;
    let (lo, hi) = MAGNITUDE;
    match v.abs() {
        a if a > hi => {
            Err(format!("{what}: {v:e} is too large (its square overflows); rescale the column below {hi:e}"))
        }
        a if a > 0.0 && a < lo => {
            Err(format!("{what}: {v:e} is too small (its square underflows); rescale the column above {lo:e}"))
        }
        _ => Ok(v),
    }
}

pub(crate) fn parse_finite(text: &str, what: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{what}: expected a finite number, found `{v}`")),
        Err(_) => Err(format!("{what}: expected a number, found `{}`", text.trim())),
    }
}

/// Reads `DIR/labels.csv` (or, if `path` is a file, that file with its directory as the root).
pub fn read_labelled(path: &Path) -> Result<Dataset, DataError> {
    let (root, labels) = if path.is_dir() {
        (path.to_path_buf(), path.join("labels.csv"))
    } else {
        (path.parent().map(Path::to_path_buf).unwrap_or_default(), path.to_path_buf())
    };
    let text = CsvText::read(&labels)?;
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).flexible(false).from_reader(&text.bytes[..]);
    let file_err = |m: String| DataError::from(FileError::File(labels.clone(), m));
    let headers = reader.headers().map_err(|e| file_err(format!("cannot read the header row: {e}")))?.clone();
    let mut col: HashMap<&str, usize> = HashMap::new();
    for (i, h) in headers.iter().enumerate() {
        if col.insert(h, i).is_some() && !h.is_empty() {
            return Err(file_err(format!("column `{h}` appears twice in the header row")));
        }
    }
    let frame_col = *col.get("frame").ok_or_else(|| file_err("no `frame` column in the header row".into()))?;
    // Error columns e0 … e{p−1}, every one of them, none twice (checked above).
    let mut indices: Vec<usize> = headers
        .iter()
        .filter_map(|h| h.strip_prefix('e').filter(|d| d.bytes().all(|b| b.is_ascii_digit())))
        .filter(|d| *d == "0" || !(d.is_empty() || d.starts_with('0')))
        .filter_map(|d| d.parse().ok())
        .collect();
    indices.sort_unstable();
    let p = indices.len();
    if p == 0 {
        return Err(file_err("no `e0` column in the header row (errors are columns e0, e1, …)".into()));
    }
    if let Some(gap) = (0..p).find(|&k| indices[k] != k) {
        let named: Vec<String> = indices.iter().map(|k| format!("e{k}")).collect();
        return Err(file_err(format!(
            "error columns {}: `e{gap}` is missing (errors are e0, e1, … without gaps)",
            named.join(", ")
        )));
    }
    if p > 6 {
        return Err(file_err(format!("{p} error columns e0…e{}; dice handles at most 6", p - 1)));
    }
    let e_cols: Vec<usize> = (0..p).map(|k| col[format!("e{k}").as_str()]).collect();
    let cov_names = cov_column_names(p);
    let cov_cols: Vec<Option<usize>> = cov_names.iter().map(|n| col.get(n.as_str()).copied()).collect();
    let cov_cols = if cov_cols.iter().all(Option::is_none) {
        None
    } else if let Some(k) = cov_cols.iter().position(Option::is_none) {
        return Err(file_err(format!(
            "column `{}` is missing: give all of {} or none",
            cov_names[k],
            cov_names.join(", ")
        )));
    } else {
        Some(cov_cols.into_iter().map(Option::unwrap).collect::<Vec<_>>())
    };
    let ts_col = col.get("timestamp").copied();
    let xy_cols = col.get("x").copied().zip(col.get("y").copied());
    let previous_col = col.get("previous").copied();

    let mut samples = Vec::new();
    let mut first_line_of = std::collections::HashMap::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = text.line(e.position());
            FileError::Line { path: labels.clone(), line, message: format!("not a valid CSV row: {e}") }
        })?;
        let line = text.line(record.position());
        let line_err = |message: String| DataError::from(FileError::Line { path: labels.clone(), line, message });
        let frame = check_relative_path(&record[frame_col]).map_err(line_err)?;
        if let Some(first) = first_line_of.insert(frame.clone(), line) {
            return Err(line_err(format!(
                "the frame `{}` has a row already, on line {first}: one row a frame",
                frame.display()
            )));
        }
        let error = e_cols
            .iter()
            .enumerate()
            .map(|(k, &c)| parse_in_range(&record[c], &format!("column `e{k}`")))
            .collect::<Result<Vec<_>, _>>()
            .map_err(line_err)?;
        let timestamp = match ts_col {
            Some(c) if !record[c].is_empty() => Some(parse_finite(&record[c], "column `timestamp`").map_err(line_err)?),
            _ => None,
        };
        let true_cov = match &cov_cols {
            None => None,
            Some(cols) => {
                let upper = cols
                    .iter()
                    .zip(&cov_names)
                    .map(|(&c, name)| parse_in_range(&record[c], &format!("column `{name}`")))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(line_err)?;
                let r = from_upper_triangle(&upper, p);
                if r.clone().cholesky().is_none() {
                    return Err(line_err("the true covariance (cov_i_j columns) is not positive definite".into()));
                }
                Some(r)
            }
        };
        let position = match xy_cols {
            Some((x, y)) if !record[x].is_empty() || !record[y].is_empty() => Some((
                parse_finite(&record[x], "column `x`").map_err(line_err)?,
                parse_finite(&record[y], "column `y`").map_err(line_err)?,
            )),
            _ => None,
        };
        let previous = match previous_col {
            Some(c) if record[c].is_empty() => None,
            Some(c) => Some(check_relative_path(&record[c]).map_err(|m| line_err(format!("column `previous`: {m}")))?),
            None => samples.last().map(|s: &Sample| s.frame.clone()),
        };
        samples.push(Sample { frame, previous, error, timestamp, true_cov, position, line });
    }
    if samples.is_empty() {
        return Err(file_err("no data rows after the header".into()));
    }
    let previous_by_row_order = previous_col.is_none();
    Ok(Dataset { root, source: labels, p, samples, mount: None, association: None, previous_by_row_order })
}

/// The values of column `name` of a labelled data set's file, one per sample in
/// the data set's order (for grouping frames into classes).
pub fn read_column(data: &Dataset, name: &str) -> Result<Vec<String>, DataError> {
    let path = &data.source;
    let file_err = |m: String| DataError::from(FileError::File(path.clone(), m));
    if path.extension().is_none_or(|e| e != "csv") {
        return Err(file_err(format!("column `{name}` is asked for, but this is not a labels.csv file")));
    }
    let text = CsvText::read(path)?;
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(&text.bytes[..]);
    let headers = reader.headers().map_err(|e| file_err(format!("cannot read the header row: {e}")))?.clone();
    let col = headers.iter().position(|h| h == name).ok_or_else(|| {
        file_err(format!("no `{name}` column in the header row ({})", headers.iter().collect::<Vec<_>>().join(", ")))
    })?;
    let mut by_line = HashMap::new();
    for record in reader.records() {
        let record = record.map_err(|e| file_err(format!("not a valid CSV file: {e}")))?;
        by_line.insert(text.line(record.position()), record[col].to_string());
    }
    data.samples
        .iter()
        .map(|s| match by_line.remove(&s.line) {
            Some(v) if !v.is_empty() => Ok(v),
            _ => Err(DataError::from(FileError::Line {
                path: path.clone(),
                line: s.line,
                message: format!("column `{name}` is empty"),
            })),
        })
        .collect()
}

/// `ds` as a labels.csv that [`read_labelled`] reads back to the same samples: the
/// columns `frame`, `previous`, `timestamp`, e0 … e{p−1}, `x`, `y` and the true
/// covariance's cov_i_j, each where any sample has it; frame paths as the data set
/// names them (relative to its root), numbers in Rust's shortest exact form.
pub fn labels_csv(ds: &Dataset) -> Vec<u8> {
    let any = |f: fn(&Sample) -> bool| ds.samples.iter().any(f);
    let (previous, timestamp) = (any(|s| s.previous.is_some()), any(|s| s.timestamp.is_some()));
    let (position, cov) = (any(|s| s.position.is_some()), any(|s| s.true_cov.is_some()));
    let mut header = vec!["frame".to_string()];
    header.extend(previous.then(|| "previous".to_string()));
    header.extend(timestamp.then(|| "timestamp".to_string()));
    header.extend((0..ds.p).map(|k| format!("e{k}")));
    if position {
        header.extend(["x".to_string(), "y".to_string()]);
    }
    if cov {
        header.extend(cov_column_names(ds.p));
    }
    let mut csv = csv::Writer::from_writer(Vec::new());
    csv.write_record(&header).expect("in memory");
    let path = |p: &Path| p.to_string_lossy().into_owned();
    let number = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    for s in &ds.samples {
        let mut row = vec![path(&s.frame)];
        row.extend(previous.then(|| s.previous.as_deref().map(path).unwrap_or_default()));
        row.extend(timestamp.then(|| number(s.timestamp)));
        row.extend(s.error.iter().map(|e| e.to_string()));
        if position {
            row.extend([number(s.position.map(|p| p.0)), number(s.position.map(|p| p.1))]);
        }
        if cov {
            match &s.true_cov {
                Some(r) => row.extend(dice_core::covariance::upper_triangle(r).iter().map(|v| v.to_string())),
                None => row.extend(std::iter::repeat_n(String::new(), cov_column_names(ds.p).len())),
            }
        }
        csv.write_record(&row).expect("in memory");
    }
    csv.into_inner().expect("in memory")
}

/// Reads a dataset directory: a labelled dataset when it has `labels.csv`, else a
/// sequence (TUM's `rgb.txt` or KITTI's `times.txt` and `poses.txt`) read with
/// `options`; of either, the samples `options.frames` names. A TUM sequence's
/// `rgb.txt` itself names its sequence, as the folder does.
pub fn read_dataset(path: &Path, options: &crate::tum::ReadOptions) -> Result<Dataset, DataError> {
    if let Some(dir) = sequence_of_index(path) {
        return crate::tum::read_sequence(dir, options);
    }
    if crate::bag::is_bag(path) && !path.join("labels.csv").is_file() {
        return Err(FileError::File(
            path.to_path_buf(),
            "a ROS 2 bag: make a labelled data set of it first, `dice labels --data BAG --image-topic … \
             --groundtruth-topic … --estimate-topic … -o DIR/labels.csv`"
                .into(),
        )
        .into());
    }
    if path.is_dir() && !path.join("labels.csv").exists() && crate::tum::is_sequence(path) {
        crate::tum::read_sequence(path, options)
    } else if path.is_dir() || path.is_file() {
        let data = Dataset { mount: options.mount, ..read_labelled(path)? };
        select_frames(data, options.frames.as_ref())
    } else {
        Err(FileError::Io(
            path.to_path_buf(),
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such dataset directory"),
        )
        .into())
    }
}

/// The samples of `data` that `frames` names (all of them without it), or an error
/// naming the data set's file where they do not fit it.
pub fn select_frames(data: Dataset, frames: Option<&crate::split::FrameSelection>) -> Result<Dataset, DataError> {
    match frames {
        Some(frames) => {
            let kept = frames.indices(data.len()).map_err(|m| FileError::File(data.source.clone(), m))?;
            Ok(data.subset(&kept))
        }
        None => Ok(data),
    }
}

/// The sequence folder a TUM `rgb.txt` given by itself belongs to.
pub fn sequence_of_index(path: &Path) -> Option<&Path> {
    let named = path.file_name().is_some_and(|n| n == "rgb.txt");
    if named && path.is_file() {
        path.parent().map(|d| if d.as_os_str().is_empty() { Path::new(".") } else { d })
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_named_column_is_read_in_sample_order_and_gaps_are_named() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "frame,e0,class\na.png,1,clean\nb.png,2,blank\n");
        let data = read_labelled(dir.path()).unwrap();
        assert_eq!(read_column(&data, "class").unwrap(), ["clean", "blank"]);
        assert!(read_column(&data, "kind").unwrap_err().to_string().contains("no `kind` column"));
        write(dir.path(), "frame,e0,class\na.png,1,clean\nb.png,2,\n");
        let data = read_labelled(dir.path()).unwrap();
        let err = read_column(&data, "class").unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("`class` is empty"), "{err}");
    }

    #[test]
    fn values_whose_squares_leave_f64_are_refused_by_column() {
        let dir = tempfile::tempdir().unwrap();
        for (row, want) in [
            ("a.png,1e200,1", "line 2: column `e0`: 1e200 is too large"),
            ("a.png,1,-1e-320", "line 2: column `e1`: -1e-320 is too small"),
        ] {
            write(dir.path(), &format!("frame,e0,e1\n{row}\n"));
            let err = read_labelled(dir.path()).unwrap_err().to_string();
            assert!(err.contains(want), "{row}: {err}");
        }
        write(dir.path(), "frame,e0,cov_0_0\na.png,1,1e250\n");
        assert!(read_labelled(dir.path()).unwrap_err().to_string().contains("column `cov_0_0`: 1e250 is too large"));
        // Zero, 1e±30 (the scaling test's) are fine.
        write(dir.path(), "frame,e0,e1\na.png,0,1e30\nb.png,1e-30,-1e30\n");
        assert_eq!(read_labelled(dir.path()).unwrap().len(), 2);
    }

    #[test]
    fn a_frame_with_two_rows_or_a_position_that_is_not_a_number_is_refused_by_line() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "frame,e0\na.png,1\nb.png,2\na.png,3\n");
        let err = read_labelled(dir.path()).unwrap_err().to_string();
        assert!(err.contains("line 4") && err.contains("`a.png` has a row already, on line 2"), "{err}");
        write(dir.path(), "frame,e0,x,y\na.png,1,0.5,2\nb.png,2,east,1\n");
        let err = read_labelled(dir.path()).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("column `x`"), "{err}");
        write(dir.path(), "frame,e0,x,y\na.png,1,0.5,2\nb.png,2,,\n");
        let data = read_labelled(dir.path()).unwrap();
        assert_eq!((data.samples[0].position, data.samples[1].position), (Some((0.5, 2.0)), None));
    }

    #[test]
    fn repeated_or_skipped_error_columns_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        for (header, want) in [
            ("frame,e0,e1,e0", "column `e0` appears twice"),
            ("frame,frame,e0", "column `frame` appears twice"),
            ("frame,e0,e1,e4", "error columns e0, e1, e4: `e2` is missing"),
            ("frame,e1,e2", "error columns e1, e2: `e0` is missing"),
        ] {
            let n = header.split(',').count();
            write(dir.path(), &format!("{header}\na.png{}\n", ",1".repeat(n - 1)));
            let err = read_labelled(dir.path()).unwrap_err().to_string();
            assert!(err.contains(want) && err.contains("labels.csv"), "{header}: {err}");
        }
        // Leading zeros are not error columns (`e01` is ignored as any other column).
        write(dir.path(), "frame,e0,e01\na.png,1,2\n");
        assert_eq!(read_labelled(dir.path()).unwrap().p, 1);
    }

    #[test]
    fn the_previous_frame_comes_from_its_column_or_else_the_row_before() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), "frame,e0\na.png,1\nb.png,2\n");
        let data = read_labelled(dir.path()).unwrap();
        assert_eq!(data.samples[0].previous, None);
        assert_eq!(data.samples[1].previous, Some(PathBuf::from("a.png")));
        // Without a previous frame a sample's pair is the frame twice.
        assert_eq!(data.previous_path(0), dir.path().join("a.png"));
        // The column wins over the order of the rows; an empty cell is "none"; subsets keep it.
        write(dir.path(), "frame,e0,previous\nb.png,1,a.png\nc.png,2,\n");
        let data = read_labelled(dir.path()).unwrap().subset(&[1, 0]);
        assert_eq!(data.previous_path(0), dir.path().join("c.png"));
        assert_eq!(data.previous_path(1), dir.path().join("a.png"));
        write(dir.path(), "frame,e0,previous\nb.png,1,a.png\nc.png,2,../b.png\n");
        let err = read_labelled(dir.path()).unwrap_err().to_string();
        assert!(err.contains("line 3") && err.contains("column `previous`") && err.contains(".."), "{err}");
    }

    fn write(dir: &Path, text: &str) -> PathBuf {
        std::fs::write(dir.join("labels.csv"), text).unwrap();
        dir.to_path_buf()
    }

    #[test]
    fn reads_errors_covariances_and_ignores_other_columns() {
        let dir = tempfile::tempdir().unwrap();
        let d = write(dir.path(), "frame,note,e1,e0,cov_0_0,cov_0_1,cov_1_1,timestamp\na/1.png,x,0.5,-1,2,0.1,1,3.5\n");
        let ds = read_labelled(&d).unwrap();
        assert_eq!(ds.p, 2);
        assert_eq!(ds.samples[0].error, vec![-1.0, 0.5]);
        assert_eq!(ds.samples[0].timestamp, Some(3.5));
        assert_eq!(ds.samples[0].true_cov.as_ref().unwrap()[(1, 0)], 0.1);
        assert_eq!(ds.samples[0].line, 2);
    }

    #[test]
    fn bad_rows_name_the_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        for (text, needle) in [
            ("frame,e0\na.png,1\nb.png,abc\n", "line 3: column `e0`: expected a number, found `abc`"),
            // CRLF line endings (the csv crate's own count is one short on them), and a BOM.
            ("frame,e0\r\na.png,1\r\nb.png,2\r\nc.png,abc\r\n", "line 4: column `e0`: expected a number"),
            ("\u{feff}frame,e0\r\na.png,1\r\nb.png,abc\r\n", "line 3: column `e0`: expected a number"),
            ("frame,e0\na.png,inf\n", "line 2: column `e0`: expected a finite number"),
            ("frame,e1\na.png,1\n", "`e0` is missing"),
            ("frame,e0\n../x.png,1\n", "line 2: frame path `../x.png` leaves the dataset directory"),
            ("frame,e0\n/etc/x.png,1\n", "is absolute"),
            ("frame,e0,e2\na.png,1,2\n", "`e1` is missing"),
            ("frame,e0,cov_0_0\na.png,1,-1\n", "not positive definite"),
            ("frame,e0\n", "no data rows"),
            ("frame,e0,e1,cov_0_0\na.png,1,1,1\n", "column `cov_0_1` is missing"),
        ] {
            write(dir.path(), text);
            let msg = read_labelled(dir.path()).unwrap_err().to_string();
            assert!(msg.contains(needle), "{text:?}: {msg}");
            assert!(msg.contains("labels.csv"), "{msg}");
        }
    }
}
