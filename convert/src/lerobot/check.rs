//! The validator: the checklist of docs/lerobot-format.md §7, run with our own
//! parquet reader, one clear message per violation (numbered by the checklist item it breaks).
//! It exists because LeRobot loads several broken layouts silently (§8 there): a task index in
//! place of the task string, all-null columns, windows that read the wrong rows.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use arrow_array::Array;
use arrow_schema::DataType;
use fowm_camera::frame::MAX_SIDE;
use serde::Serialize;

use crate::lerobot::dataset::{column_of, features_of, parquet_files, Column, FeatureDef};
use crate::lerobot::layout;
use crate::lerobot::parquet_io::{read_file, ParquetIn};
use crate::stats::QUANTILES;
use crate::video::decoder::{frame_near, TOLERANCE_S};
use crate::ConvertError;

/// One broken rule.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Violation {
    /// The checklist item (1–11).
    pub rule: u8,
    /// The file at fault, relative to the dataset.
    pub file: String,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}: {}", self.rule, self.file, self.message)
    }
}

/// What the validator found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckReport {
    /// The dataset folder.
    pub dir: PathBuf,
    /// Episodes info.json declares.
    pub episodes: u64,
    /// Frames info.json declares.
    pub frames: u64,
    /// Image cells decoded.
    pub images_decoded: u64,
    /// Everything broken, in checklist order.
    pub violations: Vec<Violation>,
    /// What could not be checked (e.g. video frame timing, which needs a video decoder).
    pub notes: Vec<String>,
}

impl CheckReport {
    /// No violations.
    pub fn ok(&self) -> bool {
        self.violations.is_empty()
    }

    /// Whether some violation of `rule` mentions `needle`.
    pub fn has(&self, rule: u8, needle: &str) -> bool {
        self.violations
            .iter()
            .any(|v| v.rule == rule && v.message.contains(needle))
    }
}

struct Checker {
    dir: PathBuf,
    v: Vec<Violation>,
}

impl Checker {
    fn fail(&mut self, rule: u8, file: impl AsRef<Path>, message: impl Into<String>) {
        let f = file.as_ref();
        let rel = f.strip_prefix(&self.dir).unwrap_or(f).display().to_string();
        self.v.push(Violation {
            rule,
            file: rel,
            message: message.into(),
        });
    }
}

fn name_ok(path: &Path, ext: &str) -> bool {
    let file = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let chunk = path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("");
    let digits = |s: &str, prefix: &str| {
        s.strip_prefix(prefix)
            .is_some_and(|d| d.len() >= 3 && d.bytes().all(|b| b.is_ascii_digit()))
    };
    digits(chunk, "chunk-") && file.strip_suffix(ext).is_some_and(|f| digits(f, "file-"))
}

fn ints(c: &Column) -> Option<Vec<i64>> {
    match c {
        Column::Float { values, dim: 1 } if values.iter().all(|v| v.fract() == 0.0) => {
            Some(values.iter().map(|&v| v as i64).collect())
        }
        _ => None,
    }
}

/// Runs every check on the dataset at `dir`. An error only when `dir` cannot be read at all;
/// everything wrong inside it is a violation in the report.
pub fn check(dir: &Path) -> Result<CheckReport, ConvertError> {
    if !dir.is_dir() {
        return Err(ConvertError::dataset(dir, "no such folder"));
    }
    let mut c = Checker {
        dir: dir.to_path_buf(),
        v: Vec::new(),
    };
    let mut notes = Vec::new();
    let info_path = dir.join("meta/info.json");
    let info: serde_json::Value = match std::fs::read(&info_path) {
        Ok(b) => match serde_json::from_slice(&b) {
            Ok(v) => v,
            Err(e) => {
                c.fail(2, &info_path, format!("not JSON: {e}"));
                return Ok(report(c, 0, 0, 0, notes));
            }
        },
        Err(e) => {
            c.fail(1, &info_path, format!("missing: {e}"));
            return Ok(report(c, 0, 0, 0, notes));
        }
    };
    // 2. info.json
    if info["codebase_version"] != "v3.0" {
        c.fail(
            2,
            &info_path,
            format!(
                "codebase_version is {}, must be \"v3.0\"",
                info["codebase_version"]
            ),
        );
    }
    let fps = info["fps"].as_u64().filter(|&f| f > 0);
    if fps.is_none() {
        c.fail(
            2,
            &info_path,
            format!("fps is {}, must be a positive integer", info["fps"]),
        );
    }
    for k in [
        "chunks_size",
        "data_files_size_in_mb",
        "video_files_size_in_mb",
    ] {
        if info[k].as_u64().is_none_or(|v| v == 0) {
            c.fail(
                2,
                &info_path,
                format!("{k} is {}, must be a positive integer", info[k]),
            );
        }
    }
    let total_episodes = info["total_episodes"].as_u64();
    let total_frames = info["total_frames"].as_u64();
    let total_tasks = info["total_tasks"].as_u64();
    for (k, v) in [
        ("total_episodes", total_episodes),
        ("total_frames", total_frames),
        ("total_tasks", total_tasks),
    ] {
        if v.is_none() {
            c.fail(
                2,
                &info_path,
                format!("{k} is {}, must be a whole number", info[k]),
            );
        }
    }
    if info["data_path"] != layout::DATA_PATH {
        c.fail(
            2,
            &info_path,
            format!(
                "data_path is {}, must be the default {:?}",
                info["data_path"],
                layout::DATA_PATH
            ),
        );
    }
    let features = match features_of(&info) {
        Ok(f) => f,
        Err(e) => {
            c.fail(3, &info_path, e);
            Vec::new()
        }
    };
    let videos: Vec<&FeatureDef> = features.iter().filter(|f| f.dtype == "video").collect();
    match (videos.is_empty(), &info["video_path"]) {
        (true, serde_json::Value::Null) => {}
        (true, v) => c.fail(
            2,
            &info_path,
            format!("video_path is {v} but there are no video features; it must be null"),
        ),
        (false, v) if v != layout::VIDEO_PATH => c.fail(
            2,
            &info_path,
            format!("video_path is {v}, must be {:?}", layout::VIDEO_PATH),
        ),
        _ => {}
    }
    let e_total = total_episodes.unwrap_or(0);
    if info["splits"]["train"] != format!("0:{e_total}").as_str() {
        c.fail(
            2,
            &info_path,
            format!(
                "splits.train is {}, must be \"0:{e_total}\"",
                info["splits"]["train"]
            ),
        );
    }
    // 3. features
    check_features(&mut c, &info_path, &info, &features);

    // 1. files
    let tasks_path = dir.join("meta/tasks.parquet");
    if !tasks_path.exists() {
        c.fail(1, &tasks_path, "missing");
    }
    let ep_files = parquet_files(&dir.join("meta/episodes"))?;
    if ep_files.is_empty() {
        c.fail(
            1,
            dir.join("meta/episodes"),
            "no meta/episodes/chunk-*/file-*.parquet",
        );
    }
    let data_files = parquet_files(&dir.join("data"))?;
    if data_files.is_empty() {
        c.fail(1, dir.join("data"), "no data/chunk-*/file-*.parquet");
    }
    for f in ep_files.iter().chain(&data_files) {
        if !name_ok(f, ".parquet") {
            c.fail(1, f, "not named chunk-NNN/file-NNN.parquet");
        }
    }

    // 8. tasks
    let tasks = check_tasks(&mut c, &tasks_path, total_tasks);

    // 4–6, 9: data
    let columns: Vec<&FeatureDef> = features.iter().filter(|f| f.dtype != "video").collect();
    let mut rows: Vec<DataRow> = Vec::new();
    let mut file_of_episode: BTreeMap<i64, BTreeSet<usize>> = BTreeMap::new();
    let mut images_decoded = 0u64;
    let mut tasks_of_episode: BTreeMap<i64, BTreeSet<i64>> = BTreeMap::new();
    for (fi, f) in data_files.iter().enumerate() {
        let file = match read_file(f) {
            Ok(x) => x,
            Err(e) => {
                c.fail(4, f, format!("unreadable: {e}"));
                continue;
            }
        };
        let before = rows.len();
        images_decoded += check_data_file(&mut c, f, &file, &columns, &mut rows);
        for r in &rows[before..] {
            file_of_episode.entry(r.episode).or_default().insert(fi);
            tasks_of_episode
                .entry(r.episode)
                .or_default()
                .insert(r.task);
        }
    }
    // 5. joined order
    let n = rows.len() as u64;
    if let Some(t) = total_frames {
        if t != n {
            c.fail(
                5,
                &info_path,
                format!("total_frames is {t} but the data files hold {n} rows"),
            );
        }
    }
    if let Some((i, r)) = rows.iter().enumerate().find(|(i, r)| r.index != *i as i64) {
        c.fail(
            5,
            dir.join("data"),
            format!(
                "row {i} (in sorted file order) has index {}; index must equal the row number",
                r.index
            ),
        );
    }
    let mut seen = BTreeSet::new();
    let mut last = None;
    for r in &rows {
        if last != Some(r.episode) {
            if !seen.insert(r.episode) {
                c.fail(
                    5,
                    dir.join("data"),
                    format!("episode {}'s rows are not contiguous", r.episode),
                );
                break;
            }
            if last.is_some_and(|l| r.episode < l) {
                c.fail(
                    5,
                    dir.join("data"),
                    format!(
                        "episode {} comes after episode {}",
                        r.episode,
                        last.unwrap_or(0)
                    ),
                );
            }
            last = Some(r.episode);
        }
    }
    for (e, files) in &file_of_episode {
        if files.len() > 1 {
            c.fail(
                5,
                dir.join("data"),
                format!("episode {e} spans {} data files", files.len()),
            );
        }
    }
    if let Some(te) = total_episodes {
        if te != seen.len() as u64 {
            c.fail(
                5,
                &info_path,
                format!(
                    "total_episodes is {te} but the data holds {} episodes",
                    seen.len()
                ),
            );
        }
    }
    // 6. per episode
    let mut spans: BTreeMap<i64, (i64, i64)> = BTreeMap::new();
    let fps_f = fps.unwrap_or(1) as f64;
    let mut start = 0;
    while start < rows.len() {
        let e = rows[start].episode;
        let end = start + rows[start..].iter().take_while(|r| r.episode == e).count();
        spans.insert(e, (rows[start].index, rows[end - 1].index + 1));
        for (k, r) in rows[start..end].iter().enumerate() {
            if r.frame != k as i64 {
                c.fail(
                    6,
                    dir.join("data"),
                    format!("episode {e}, row {k}: frame_index is {}", r.frame),
                );
                break;
            }
            if (r.timestamp - k as f64 / fps_f).abs() >= 1e-4 {
                c.fail(
                    6,
                    dir.join("data"),
                    format!(
                        "episode {e}, frame {k}: timestamp {} is not frame_index/fps = {}",
                        r.timestamp,
                        k as f64 / fps_f
                    ),
                );
                break;
            }
            if r.task < 0 || total_tasks.is_some_and(|t| r.task as u64 >= t) {
                c.fail(
                    6,
                    dir.join("data"),
                    format!(
                        "episode {e}, frame {k}: task_index {} is outside [0, total_tasks)",
                        r.task
                    ),
                );
                break;
            }
        }
        start = end;
    }
    // 7. episodes metadata
    let mut video_spans = Vec::new();
    check_episodes(
        &mut c,
        dir,
        &ep_files,
        total_episodes,
        &spans,
        &file_of_episode,
        &data_files,
        &tasks_of_episode,
        &tasks,
        &videos,
        fps_f,
        &mut video_spans,
    );
    // 10. videos: each file's stream, and a frame for every row
    if !videos.is_empty() {
        check_videos(&mut c, &videos, &video_spans, fps_f, &mut notes);
    }
    // 11. stats
    check_stats(&mut c, dir, &features, n);
    Ok(report(
        c,
        total_episodes.unwrap_or(0),
        total_frames.unwrap_or(0),
        images_decoded,
        notes,
    ))
}

fn report(
    c: Checker,
    episodes: u64,
    frames: u64,
    images_decoded: u64,
    notes: Vec<String>,
) -> CheckReport {
    let mut violations = c.v;
    violations.sort_by_key(|v| v.rule);
    CheckReport {
        dir: c.dir,
        episodes,
        frames,
        images_decoded,
        violations,
        notes,
    }
}

fn check_features(c: &mut Checker, path: &Path, info: &serde_json::Value, features: &[FeatureDef]) {
    let raw = info["features"].as_object();
    for f in features {
        if f.name.contains('/') {
            c.fail(3, path, format!("feature name {:?} contains '/'", f.name));
        }
        let entry = raw.and_then(|r| r.get(&f.name));
        match entry.map(|e| &e["names"]) {
            None => c.fail(
                3,
                path,
                format!("feature {} has no names key (use null)", f.name),
            ),
            Some(serde_json::Value::Null) | Some(serde_json::Value::Object(_)) => {}
            Some(serde_json::Value::Array(a)) => {
                if f.shape.len() == 1 && f.shape[0] > 1 && a.len() != f.shape[0] {
                    c.fail(
                        3,
                        path,
                        format!(
                            "feature {} has {} names for shape {:?}",
                            f.name,
                            a.len(),
                            f.shape
                        ),
                    );
                }
            }
            Some(other) => c.fail(
                3,
                path,
                format!(
                    "feature {}'s names is {other}, must be null or a list",
                    f.name
                ),
            ),
        }
        if f.dtype == "image" || f.dtype == "video" {
            let names_ok = f
                .names
                .as_deref()
                .is_some_and(|n| n == ["height", "width", "channels"]);
            if f.shape.len() != 3 || !names_ok {
                c.fail(3, path, format!("camera feature {} must have shape [H, W, C] with names [height, width, channels]", f.name));
            }
        }
    }
    for (name, dtype) in layout::DEFAULT_FEATURES {
        match features.iter().find(|f| f.name == name) {
            None => c.fail(3, path, format!("default feature {name} is missing")),
            Some(f) if f.dtype != dtype || f.shape != [1] => c.fail(
                3,
                path,
                format!(
                    "default feature {name} is {} {:?}, must be {dtype} [1]",
                    f.dtype, f.shape
                ),
            ),
            _ => {}
        }
    }
}

fn check_tasks(c: &mut Checker, path: &Path, total: Option<u64>) -> Vec<String> {
    if !path.exists() {
        return Vec::new();
    }
    let t = match read_file(path) {
        Ok(t) => t,
        Err(e) => {
            c.fail(8, path, format!("unreadable: {e}"));
            return Vec::new();
        }
    };
    match t.metadata.get("pandas").and_then(|p| serde_json::from_str::<serde_json::Value>(p).ok()) {
        Some(p) if p["index_columns"] == serde_json::json!(["task"]) => {}
        Some(p) => c.fail(8, path, format!("pandas metadata index_columns is {}, must be [\"task\"] (else pandas reads the task string as a number)", p["index_columns"])),
        None => c.fail(8, path, "no pandas metadata making `task` the index: pandas would give task_index numbers instead of task strings"),
    }
    let mut idx = Vec::new();
    let mut names = Vec::new();
    for b in &t.batches {
        match b
            .column_by_name("task_index")
            .map(|a| column_of(a.as_ref()))
        {
            Some(Ok(col)) => match ints(&col) {
                Some(v) => idx.extend(v),
                None => c.fail(8, path, "task_index is not an integer column"),
            },
            _ => c.fail(8, path, "no readable task_index column"),
        }
        match b.column_by_name("task").map(|a| column_of(a.as_ref())) {
            Some(Ok(Column::Text(v))) => names.extend(v),
            _ => c.fail(8, path, "no task column of strings"),
        }
    }
    if idx.iter().enumerate().any(|(i, &v)| v != i as i64) {
        c.fail(8, path, "task_index must be 0..T-1 in row order");
    }
    if let Some(tt) = total {
        if tt != names.len() as u64 {
            c.fail(
                8,
                path,
                format!("{} tasks but total_tasks is {tt}", names.len()),
            );
        }
    }
    let unique: BTreeSet<&String> = names.iter().collect();
    if unique.len() != names.len() {
        c.fail(8, path, "task strings are not unique");
    }
    names
}

struct DataRow {
    index: i64,
    episode: i64,
    frame: i64,
    task: i64,
    timestamp: f64,
}

fn check_data_file(
    c: &mut Checker,
    path: &Path,
    file: &ParquetIn,
    features: &[&FeatureDef],
    rows: &mut Vec<DataRow>,
) -> u64 {
    let have: BTreeSet<String> = file
        .schema
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    let want: BTreeSet<String> = features.iter().map(|f| f.name.clone()).collect();
    for m in want.difference(&have) {
        c.fail(
            4,
            path,
            format!("column {m} is missing (LeRobot would load it as all-null)"),
        );
    }
    for x in have.difference(&want) {
        c.fail(
            4,
            path,
            format!("column {x} is not a feature of info.json (LeRobot refuses extra columns)"),
        );
    }
    let mut decoded = 0;
    for f in features {
        let Some(field) = file.schema.field_with_name(&f.name).ok() else {
            continue;
        };
        let t = field.data_type();
        let ok = match f.dtype.as_str() {
            "image" => matches!(t, DataType::Struct(fs) if fs.iter().any(|x| x.name() == "bytes")),
            "string" => matches!(t, DataType::Utf8 | DataType::LargeUtf8),
            d => match (layout::numeric_type(d, &f.shape), t) {
                (Some(DataType::FixedSizeList(_, n)), DataType::FixedSizeList(_, m)) => n == *m,
                (
                    Some(DataType::FixedSizeList(_, _)),
                    DataType::List(_) | DataType::LargeList(_),
                ) => true,
                (Some(want), got) => {
                    &want == got
                        || (f.shape == [1]
                            && !matches!(
                                got,
                                DataType::List(_)
                                    | DataType::LargeList(_)
                                    | DataType::FixedSizeList(_, _)
                                    | DataType::Struct(_)
                            ))
                }
                (None, _) => true,
            },
        };
        if !ok {
            let hint = if f.shape == [1]
                && matches!(
                    t,
                    DataType::List(_) | DataType::FixedSizeList(_, _) | DataType::LargeList(_)
                ) {
                " (a shape [1] feature must be a plain scalar column, not a 1-element list)"
            } else {
                ""
            };
            c.fail(
                4,
                path,
                format!(
                    "column {} is {t}, which does not fit {} {:?}{hint}",
                    f.name, f.dtype, f.shape
                ),
            );
        }
    }
    let mut defaults: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for b in &file.batches {
        for f in features {
            let Some(a) = b.column_by_name(&f.name) else {
                continue;
            };
            match column_of(a.as_ref()) {
                Err(e) => {
                    c.fail(4, path, format!("column {}: {e}", f.name));
                }
                Ok(Column::Image(imgs)) => {
                    for (k, img) in imgs.iter().enumerate() {
                        decoded += 1;
                        if let Err(e) = check_png(img, &f.shape) {
                            c.fail(9, path, format!("{} row {k} of this file: {e}", f.name));
                            break;
                        }
                    }
                }
                Ok(Column::Float { values, dim }) => {
                    // NaN and infinity load silently and poison every statistic and loss.
                    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                        c.fail(
                            4,
                            path,
                            format!(
                                "column {} holds {} in row {} of this file; numeric features must \
                                 be finite",
                                f.name,
                                values[k],
                                k / dim.max(1)
                            ),
                        );
                    }
                    if dim != 1 && f.shape.len() == 1 && dim != f.shape[0] {
                        c.fail(
                            4,
                            path,
                            format!(
                                "column {} holds {dim} values per row, shape says {}",
                                f.name, f.shape[0]
                            ),
                        );
                    }
                    if let Some(d) = layout::DEFAULT_FEATURES.iter().find(|(n, _)| *n == f.name) {
                        defaults.entry(d.0).or_default().extend(values);
                    }
                }
                Ok(_) => {}
            }
        }
    }
    let get = |n: &str| defaults.get(n).cloned().unwrap_or_default();
    let (index, episode, frame, task, ts) = (
        get("index"),
        get("episode_index"),
        get("frame_index"),
        get("task_index"),
        get("timestamp"),
    );
    let n = index.len();
    if [episode.len(), frame.len(), task.len(), ts.len()]
        .iter()
        .all(|&l| l == n)
    {
        for i in 0..n {
            rows.push(DataRow {
                index: index[i] as i64,
                episode: episode[i] as i64,
                frame: frame[i] as i64,
                task: task[i] as i64,
                timestamp: ts[i],
            });
        }
    }
    decoded
}

fn check_png(bytes: &[u8], shape: &[usize]) -> Result<(), String> {
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Err("the cell is not a PNG file".into());
    }
    let d = png::Decoder::new(std::io::Cursor::new(bytes));
    let r = d
        .read_info()
        .map_err(|e| format!("PNG does not decode: {e}"))?;
    let i = r.info();
    let ok_colour = matches!(
        (i.color_type, i.bit_depth),
        (png::ColorType::Rgb, png::BitDepth::Eight)
            | (png::ColorType::Grayscale, png::BitDepth::Eight)
            | (png::ColorType::Grayscale, png::BitDepth::Sixteen)
    );
    if !ok_colour {
        return Err(format!(
            "PNG is {:?} {:?}-bit; it must be 8-bit RGB (L or 16-bit for depth)",
            i.color_type, i.bit_depth as u8
        ));
    }
    if shape.len() == 3 && (i.height as usize != shape[0] || i.width as usize != shape[1]) {
        return Err(format!(
            "PNG is {}x{}, the feature is {}x{}",
            i.width, i.height, shape[1], shape[0]
        ));
    }
    // Decode the pixels too (every chunk's CRC is checked on the way): a header that reads is
    // not an image that loads. The size was checked above, so the buffer is the feature's.
    let (width, height) = (i.width as usize, i.height as usize);
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(format!(
            "PNG is {width}x{height}, larger than {MAX_SIDE} a side"
        ));
    }
    let mut r = r;
    let mut buf = vec![0; r.output_buffer_size()];
    r.next_frame(&mut buf)
        .map_err(|e| format!("PNG pixels do not decode: {e}"))?;
    r.finish()
        .map_err(|e| format!("PNG does not decode to its end: {e}"))?;
    Ok(())
}

/// One episode's stretch of one camera's video file, as the episodes metadata places it.
struct VideoSpan {
    key: String,
    file: PathBuf,
    episode: i64,
    from_t: f64,
    rows: u64,
}

/// Rule 10 on the files themselves (with ffprobe, no decoding): each MP4 referenced has one
/// video stream of the feature's size at the dataset's fps, and every row of every episode has
/// a frame within LeRobot's tolerance of `from_timestamp + frame_index / fps`, so the file covers
/// the episode and its frame count agrees with fps.
fn check_videos(
    c: &mut Checker,
    videos: &[&FeatureDef],
    spans: &[VideoSpan],
    fps: f64,
    notes: &mut Vec<String>,
) {
    let mut files: BTreeMap<&Path, Vec<&VideoSpan>> = BTreeMap::new();
    for s in spans.iter().filter(|s| s.file.exists()) {
        files.entry(s.file.as_path()).or_default().push(s);
    }
    let mut frames_checked = 0u64;
    for (file, in_file) in files {
        let key = &in_file[0].key;
        let info = match crate::video::probe(file) {
            Ok(i) => i,
            Err(ConvertError::Tool { tool, why }) => {
                notes.push(format!(
                    "video frames not checked: {tool} would not run ({why})"
                ));
                return;
            }
            Err(e) => {
                c.fail(10, file, format!("unreadable as video: {e}"));
                continue;
            }
        };
        if info.codec.is_empty() || info.codec == "none" {
            c.fail(
                10,
                file,
                format!(
                    "its stream's codec (tag {:?}) is not one ffmpeg can decode",
                    info.codec_tag
                ),
            );
        }
        if let Some(f) = videos.iter().find(|f| &f.name == key) {
            if let [h, w, _] = f.shape[..] {
                if (info.width as usize, info.height as usize) != (w, h) {
                    c.fail(
                        10,
                        file,
                        format!(
                            "the stream is {}×{}, but {key} has shape [{h}, {w}, 3]",
                            info.width, info.height
                        ),
                    );
                }
            }
        }
        let rate = info.fps.0 as f64 / info.fps.1.max(1) as f64;
        if (rate - fps).abs() > 1e-6 {
            c.fail(
                10,
                file,
                format!("the stream runs at {rate} fps, not the dataset's {fps}"),
            );
        }
        let times = match crate::video::frame_times(file) {
            Ok(t) => t,
            Err(e) => {
                c.fail(10, file, format!("frame times unreadable: {e}"));
                continue;
            }
        };
        for s in in_file {
            let row_time = |k: u64| s.from_t + k as f64 / fps;
            let missing = (0..s.rows).find(|&k| frame_near(&times, row_time(k)).is_none());
            frames_checked += s.rows;
            if let Some(k) = missing {
                let t = row_time(k);
                let end = times.last().copied().unwrap_or(0.0);
                c.fail(
                    10,
                    file,
                    format!(
                        "episode {}: no frame within {TOLERANCE_S} s of {t:.6} s (frame_index {k}); the file's {} frames run from {:.6} to {end:.6} s",
                        s.episode,
                        times.len(),
                        times.first().copied().unwrap_or(0.0)
                    ),
                );
            }
        }
    }
    notes.push(format!(
        "video: {frames_checked} rows matched to a frame within {TOLERANCE_S} s (times from ffprobe; pixels are decoded by LeRobot's loader, not here)"
    ));
}

#[allow(clippy::too_many_arguments)]
fn check_episodes(
    c: &mut Checker,
    dir: &Path,
    files: &[PathBuf],
    total: Option<u64>,
    spans: &BTreeMap<i64, (i64, i64)>,
    file_of: &BTreeMap<i64, BTreeSet<usize>>,
    data_files: &[PathBuf],
    tasks_of: &BTreeMap<i64, BTreeSet<i64>>,
    tasks: &[String],
    videos: &[&FeatureDef],
    fps: f64,
    video_spans: &mut Vec<VideoSpan>,
) {
    let mut row = 0i64;
    let mut prev_to = 0i64;
    let mut video_end: BTreeMap<(String, u64, u64), f64> = BTreeMap::new();
    for f in files {
        let file = match read_file(f) {
            Ok(x) => x,
            Err(e) => {
                c.fail(7, f, format!("unreadable: {e}"));
                continue;
            }
        };
        let col = |b: &arrow_array::RecordBatch, n: &str| {
            b.column_by_name(n).map(|a| column_of(a.as_ref()))
        };
        for b in &file.batches {
            let get_ints = |n: &str, c: &mut Checker| -> Option<Vec<i64>> {
                match col(b, n) {
                    Some(Ok(x)) => match ints(&x) {
                        Some(v) => Some(v),
                        None => {
                            c.fail(7, f, format!("{n} must be an integer column"));
                            None
                        }
                    },
                    _ => {
                        c.fail(7, f, format!("column {n} is missing"));
                        None
                    }
                }
            };
            let ep = get_ints("episode_index", c);
            let len = get_ints("length", c);
            let from = get_ints("dataset_from_index", c);
            let to = get_ints("dataset_to_index", c);
            let dc = get_ints("data/chunk_index", c);
            let df = get_ints("data/file_index", c);
            let mc = get_ints("meta/episodes/chunk_index", c);
            let mf = get_ints("meta/episodes/file_index", c);
            let mut video_cols = Vec::new();
            for v in videos {
                let mut cols = Vec::new();
                for k in [
                    "chunk_index",
                    "file_index",
                    "from_timestamp",
                    "to_timestamp",
                ] {
                    match col(b, &format!("videos/{}/{k}", v.name)) {
                        Some(Ok(Column::Float { values, dim: 1 })) => cols.push(values),
                        _ => c.fail(
                            7,
                            f,
                            format!("column videos/{}/{k} is missing or not numeric", v.name),
                        ),
                    }
                }
                if cols.len() == 4 {
                    video_cols.push((v.name.clone(), cols));
                }
            }
            let ep_tasks: Option<Vec<Vec<String>>> = match b.column_by_name("tasks") {
                Some(a) => match a.data_type() {
                    DataType::List(_) => {
                        use arrow_array::cast::AsArray;
                        let l = a.as_list::<i32>();
                        Some(
                            (0..l.len())
                                .map(|i| match column_of(l.value(i).as_ref()) {
                                    Ok(Column::Text(t)) => t,
                                    _ => Vec::new(),
                                })
                                .collect(),
                        )
                    }
                    other => {
                        c.fail(7, f, format!("tasks is {other}, must be a list of strings"));
                        None
                    }
                },
                None => {
                    c.fail(7, f, "column tasks is missing");
                    None
                }
            };
            let Some(ep) = ep else { continue };
            for (k, &e) in ep.iter().enumerate() {
                if e != row {
                    c.fail(7, f, format!("row {row} holds episode_index {e}; rows must be episodes 0..E-1 in order"));
                    return;
                }
                row += 1;
                let Some(&(a, z)) = spans.get(&e) else {
                    c.fail(7, f, format!("episode {e} has no rows in the data files"));
                    continue;
                };
                if let Some(l) = len.as_ref().map(|v| v[k]) {
                    if l != z - a {
                        c.fail(
                            7,
                            f,
                            format!("episode {e}: length {l}, but the data holds {} rows", z - a),
                        );
                    }
                }
                if let (Some(fr), Some(t)) =
                    (from.as_ref().map(|v| v[k]), to.as_ref().map(|v| v[k]))
                {
                    if fr != a || t != z {
                        c.fail(7, f, format!("episode {e}: dataset_from/to_index {fr}..{t}, but its rows have index {a}..{z}"));
                    }
                    if fr != prev_to {
                        c.fail(
                            7,
                            f,
                            format!(
                                "episode {e} starts at {fr}, the previous one ended at {prev_to}"
                            ),
                        );
                    }
                    prev_to = t;
                }
                if let (Some(ch), Some(fi_)) =
                    (dc.as_ref().map(|v| v[k]), df.as_ref().map(|v| v[k]))
                {
                    let named = dir.join(layout::data_file(ch as u64, fi_ as u64));
                    let holds = file_of
                        .get(&e)
                        .and_then(|s| s.iter().next())
                        .map(|&i| &data_files[i]);
                    if holds != Some(&named) {
                        c.fail(7, f, format!("episode {e}: data/chunk_index,file_index point at {}, which does not hold its rows", named.strip_prefix(dir).unwrap_or(&named).display()));
                    }
                }
                if let (Some(ch), Some(fx)) = (mc.as_ref().map(|v| v[k]), mf.as_ref().map(|v| v[k]))
                {
                    if dir.join(layout::episodes_file(ch as u64, fx as u64)) != *f {
                        c.fail(7, f, format!("episode {e}: meta/episodes/* point at chunk {ch} file {fx}, not this file"));
                    }
                }
                for (key, cols) in &video_cols {
                    let (ch, fx, from_t, to_t) =
                        (cols[0][k] as u64, cols[1][k] as u64, cols[2][k], cols[3][k]);
                    let mp4 = dir.join(format!("videos/{key}/chunk-{ch:03}/file-{fx:03}.mp4"));
                    if !mp4.exists() {
                        c.fail(
                            10,
                            f,
                            format!(
                                "episode {e}: {} is missing",
                                mp4.strip_prefix(dir).unwrap_or(&mp4).display()
                            ),
                        );
                    }
                    let len_s = (z - a) as f64 / fps;
                    if ((to_t - from_t) - len_s).abs() >= 1e-4 {
                        c.fail(10, f, format!("episode {e}: {key} spans {from_t}..{to_t} s, but {} frames at {fps} fps take {len_s} s", z - a));
                    }
                    video_spans.push(VideoSpan {
                        key: key.clone(),
                        file: mp4.clone(),
                        episode: e,
                        from_t,
                        rows: (z - a) as u64,
                    });
                    let prev = video_end.insert((key.clone(), ch, fx), to_t).unwrap_or(0.0);
                    if (from_t - prev).abs() >= 1e-4 {
                        c.fail(10, f, format!(
                            "episode {e}: {key} from_timestamp is {from_t} s, but the episodes before it in that file end at {prev} s (LeRobot would fail with FrameTimestampError, or silently show other frames)"
                        ));
                    }
                }
                if let Some(t) = ep_tasks.as_ref().map(|v| &v[k]) {
                    let want: BTreeSet<&str> = tasks_of
                        .get(&e)
                        .into_iter()
                        .flatten()
                        .filter_map(|&i| tasks.get(i as usize).map(|s| s.as_str()))
                        .collect();
                    let got: BTreeSet<&str> = t.iter().map(|s| s.as_str()).collect();
                    if want != got {
                        c.fail(
                            7,
                            f,
                            format!("episode {e}: tasks {got:?}, but its rows use {want:?}"),
                        );
                    }
                }
            }
        }
    }
    if let Some(t) = total {
        if row as u64 != t {
            c.fail(
                7,
                dir.join("meta/episodes"),
                format!("{row} episode rows but total_episodes is {t}"),
            );
        }
    }
}

fn check_stats(c: &mut Checker, dir: &Path, features: &[FeatureDef], frames: u64) {
    let path = dir.join("meta/stats.json");
    let stats: serde_json::Value = match std::fs::read(&path).map(|b| serde_json::from_slice(&b)) {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => return c.fail(11, &path, format!("not JSON: {e}")),
        Err(_) => return c.fail(11, &path, "missing (LeRobot trains with it)"),
    };
    let names: Vec<&str> = ["min", "max", "mean", "std", "count"]
        .into_iter()
        .chain(QUANTILES.iter().map(|(n, _)| *n))
        .collect();
    for f in features
        .iter()
        .filter(|f| f.dtype != "string" && f.dtype != "language")
    {
        let camera = f.dtype == "image" || f.dtype == "video";
        let Some(s) = stats.get(&f.name) else {
            c.fail(11, &path, format!("no statistics for {}", f.name));
            continue;
        };
        let mut flat: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
        for n in &names {
            let Some(v) = s.get(*n) else {
                c.fail(11, &path, format!("{} has no {n}", f.name));
                continue;
            };
            if *n == "count" {
                match v.as_array().map(|a| a.as_slice()) {
                    Some([x]) if x.as_u64().is_some() => {
                        if !camera && x.as_u64() != Some(frames) {
                            c.fail(
                                11,
                                &path,
                                format!("{} count is {x}, the dataset has {frames} frames", f.name),
                            );
                        }
                    }
                    _ => c.fail(11, &path, format!("{} count is {v}, must be [N]", f.name)),
                }
                continue;
            }
            let vals: Option<Vec<f64>> = if camera {
                v.as_array().filter(|a| a.len() == 3).and_then(|a| {
                    a.iter()
                        .map(|ch| {
                            ch.as_array()
                                .filter(|x| x.len() == 1)
                                .and_then(|x| x[0].as_array())
                                .filter(|x| x.len() == 1)
                                .and_then(|x| x[0].as_f64())
                        })
                        .collect()
                })
            } else {
                v.as_array()
                    .and_then(|a| a.iter().map(|x| x.as_f64()).collect())
            };
            match vals {
                None if camera => c.fail(
                    11,
                    &path,
                    format!(
                        "{} {n} must have shape (3, 1, 1): [[[r]], [[g]], [[b]]]",
                        f.name
                    ),
                ),
                None => c.fail(
                    11,
                    &path,
                    format!("{} {n} is not a list of numbers", f.name),
                ),
                Some(vals) => {
                    let want = if camera {
                        3
                    } else {
                        f.shape.iter().product::<usize>()
                    };
                    if !camera && vals.len() != want {
                        c.fail(
                            11,
                            &path,
                            format!(
                                "{} {n} has {} values, shape {:?} needs {want}",
                                f.name,
                                vals.len(),
                                f.shape
                            ),
                        );
                    }
                    if vals.iter().any(|x| !x.is_finite()) {
                        c.fail(11, &path, format!("{} {n} is not finite", f.name));
                    }
                    if camera && vals.iter().any(|x| !(0.0..=1.0).contains(x)) {
                        c.fail(
                            11,
                            &path,
                            format!(
                                "{} {n} is outside [0, 1] (pixel statistics are scaled)",
                                f.name
                            ),
                        );
                    }
                    flat.insert(n, vals);
                }
            }
        }
        if let Some(sd) = flat.get("std") {
            if sd.iter().any(|&x| x < 0.0) {
                c.fail(11, &path, format!("{} std is negative", f.name));
            }
        }
        let order = ["min", "q01", "q10", "q50", "q90", "q99", "max"];
        for w in order.windows(2) {
            if let (Some(a), Some(b)) = (flat.get(w[0]), flat.get(w[1])) {
                if a.iter().zip(b).any(|(x, y)| x > &(y + 1e-9)) {
                    c.fail(11, &path, format!("{}: {} exceeds {}", f.name, w[0], w[1]));
                }
            }
        }
    }
    // The per-episode columns must be there too.
    if let Ok(files) = parquet_files(&dir.join("meta/episodes")) {
        for file in files {
            let Ok(p) = read_file(&file) else { continue };
            for f in features
                .iter()
                .filter(|f| f.dtype != "string" && f.dtype != "language")
            {
                for n in &names {
                    if p.schema
                        .field_with_name(&format!("stats/{}/{n}", f.name))
                        .is_err()
                    {
                        c.fail(11, &file, format!("column stats/{}/{n} is missing", f.name));
                    }
                }
            }
        }
    }
}
