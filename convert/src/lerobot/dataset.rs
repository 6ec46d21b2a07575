//! Reading a LeRobot v3.0 dataset folder: info.json, the tasks, and the data files episode by
//! episode (one data file in memory at a time), each column decoded into plain values. Used by
//! import and by buffers built straight from a dataset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::types::{
    Float32Type, Float64Type, Int16Type, Int32Type, Int64Type, Int8Type, UInt8Type,
};
use arrow_array::{Array, GenericListArray, OffsetSizeTrait, RecordBatch};
use arrow_schema::DataType;

use crate::lerobot::parquet_io::read_file;
use crate::ConvertError;

/// One feature of info.json.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureDef {
    /// Its name (a column, or a video key).
    pub name: String,
    /// `float32`, `int64`, `bool`, `image`, `video`, `string`, ...
    pub dtype: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Per-dimension names, when given as a list.
    pub names: Option<Vec<String>>,
}

/// The values of one column over some rows.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// Numbers, `dim` per row, row-major (bools as 0/1 live in [`Column::Bool`]).
    Float {
        /// Values.
        values: Vec<f64>,
        /// Values per row.
        dim: usize,
    },
    /// Booleans, one per row.
    Bool(Vec<bool>),
    /// Encoded images (PNG or JPEG bytes), one per row.
    Image(Vec<Vec<u8>>),
    /// Strings, one per row.
    Text(Vec<String>),
}

impl Column {
    /// Rows held.
    pub fn rows(&self) -> usize {
        match self {
            Column::Float { values, dim } => values.len() / (*dim).max(1),
            Column::Bool(v) => v.len(),
            Column::Image(v) => v.len(),
            Column::Text(v) => v.len(),
        }
    }
}

/// A numeric, boolean, image or string Arrow array as plain values; `why` says what it is
/// otherwise, or where it holds nulls.
pub fn column_of(a: &dyn Array) -> Result<Column, String> {
    if a.null_count() > 0 && !matches!(a.data_type(), DataType::Struct(_)) {
        return Err(format!("{} of {} values are null", a.null_count(), a.len()));
    }
    Ok(match a.data_type() {
        DataType::Boolean => {
            Column::Bool(a.as_boolean().iter().map(|v| v.unwrap_or(false)).collect())
        }
        DataType::Utf8 => Column::Text(
            a.as_string::<i32>()
                .iter()
                .map(|v| v.unwrap_or("").to_string())
                .collect(),
        ),
        DataType::LargeUtf8 => Column::Text(
            a.as_string::<i64>()
                .iter()
                .map(|v| v.unwrap_or("").to_string())
                .collect(),
        ),
        DataType::FixedSizeList(_, n) => {
            let l = a.as_fixed_size_list();
            let values = scalars(l.values().as_ref())?;
            let dim = *n as usize;
            let want = l.len() * dim;
            let offset = l.offset() * dim;
            Column::Float {
                values: values[offset..offset + want].to_vec(),
                dim,
            }
        }
        DataType::List(_) | DataType::LargeList(_) => {
            let (lens, values) = match a.data_type() {
                DataType::List(_) => list_values(a.as_list::<i32>())?,
                _ => list_values(a.as_list::<i64>())?,
            };
            let dim = lens.first().copied().unwrap_or(0);
            if lens.iter().any(|&n| n != dim) {
                return Err("rows hold lists of different lengths".into());
            }
            Column::Float { values, dim }
        }
        DataType::Struct(fields) => {
            let s = a.as_struct();
            let i = fields
                .iter()
                .position(|f| f.name() == "bytes")
                .ok_or("a struct column without a bytes field")?;
            let b = s.column(i);
            if b.null_count() > 0 {
                return Err(format!("{} image cells have no bytes", b.null_count()));
            }
            let imgs = match b.data_type() {
                DataType::Binary => b
                    .as_binary::<i32>()
                    .iter()
                    .map(|v| v.unwrap_or_default().to_vec())
                    .collect(),
                DataType::LargeBinary => b
                    .as_binary::<i64>()
                    .iter()
                    .map(|v| v.unwrap_or_default().to_vec())
                    .collect(),
                other => return Err(format!("image bytes stored as {other}")),
            };
            Column::Image(imgs)
        }
        _ => Column::Float {
            values: scalars(a)?,
            dim: 1,
        },
    })
}

/// Each row's list length and all values, row after row.
fn list_values<O: OffsetSizeTrait>(
    l: &GenericListArray<O>,
) -> Result<(Vec<usize>, Vec<f64>), String> {
    let mut values = Vec::new();
    let mut lens = Vec::with_capacity(l.len());
    for i in 0..l.len() {
        let v = scalars(l.value(i).as_ref())?;
        lens.push(v.len());
        values.extend(v);
    }
    Ok((lens, values))
}

fn scalars(a: &dyn Array) -> Result<Vec<f64>, String> {
    if a.null_count() > 0 {
        return Err(format!("{} of {} values are null", a.null_count(), a.len()));
    }
    // Every numeric type widened to f64 (exact for the integers an index or count holds).
    macro_rules! widen {
        ($t:ty) => {
            a.as_primitive::<$t>()
                .values()
                .iter()
                .map(|&v| v as f64)
                .collect()
        };
    }
    Ok(match a.data_type() {
        DataType::Float32 => widen!(Float32Type),
        DataType::Float64 => a.as_primitive::<Float64Type>().values().to_vec(),
        DataType::Int64 => widen!(Int64Type),
        DataType::Int32 => widen!(Int32Type),
        DataType::Int16 => widen!(Int16Type),
        DataType::Int8 => widen!(Int8Type),
        DataType::UInt8 => widen!(UInt8Type),
        DataType::Boolean => a
            .as_boolean()
            .iter()
            .map(|v| f64::from(u8::from(v.unwrap_or(false))))
            .collect(),
        other => return Err(format!("{other} is not a number type")),
    })
}

/// An opened dataset.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The folder holding `meta/`.
    pub root: PathBuf,
    /// info.json as read.
    pub info: serde_json::Value,
    /// Frames per second.
    pub fps: u32,
    /// Features in info.json order.
    pub features: Vec<FeatureDef>,
    /// Task strings by task_index.
    pub tasks: Vec<String>,
    /// The data files, sorted as LeRobot joins them.
    pub data_files: Vec<PathBuf>,
}

/// Where one episode's frames of one video feature are.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoPlace {
    /// The MP4.
    pub file: PathBuf,
    /// Seconds into it where the episode's first frame is.
    pub from_timestamp: f64,
}

/// One episode's rows.
#[derive(Debug, Clone)]
pub struct DatasetEpisode {
    /// Its `episode_index`.
    pub index: u64,
    /// The task string of its first row.
    pub task: String,
    /// Rows.
    pub rows: usize,
    /// Every column of its rows.
    pub columns: BTreeMap<String, Column>,
}

/// Sorted `dir/*/*.parquet` (LeRobot's glob and order).
pub fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, ConvertError> {
    let mut out = Vec::new();
    let rd = match std::fs::read_dir(dir) {
        Ok(r) => r,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(ConvertError::io(dir, e)),
    };
    for sub in rd {
        let sub = sub.map_err(|e| ConvertError::io(dir, e))?.path();
        if !sub.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&sub).map_err(|e| ConvertError::io(&sub, e))? {
            let f = f.map_err(|e| ConvertError::io(&sub, e))?.path();
            if f.extension().is_some_and(|x| x == "parquet") {
                out.push(f);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The features of an info.json value.
pub fn features_of(info: &serde_json::Value) -> Result<Vec<FeatureDef>, String> {
    let obj = info["features"]
        .as_object()
        .ok_or("info.json has no features object")?;
    let mut out = Vec::new();
    for (name, f) in obj {
        let dtype = f["dtype"]
            .as_str()
            .ok_or(format!("feature {name} has no dtype"))?
            .to_string();
        let shape = f["shape"]
            .as_array()
            .and_then(|s| {
                s.iter()
                    .map(|d| d.as_u64().map(|d| d as usize))
                    .collect::<Option<Vec<_>>>()
            })
            .ok_or(format!(
                "feature {name}'s shape is not a list of whole numbers"
            ))?;
        let names = f["names"].as_array().map(|v| {
            v.iter()
                .filter_map(|x| x.as_str().map(String::from))
                .collect()
        });
        out.push(FeatureDef {
            name: name.clone(),
            dtype,
            shape,
            names,
        });
    }
    Ok(out)
}

/// The tasks of a tasks.parquet: the `task` column (written as the pandas index), by
/// `task_index`.
pub fn read_tasks(path: &Path) -> Result<Vec<String>, ConvertError> {
    let t = read_file(path)?;
    let mut pairs = Vec::new();
    for b in &t.batches {
        let idx = named(b, "task_index").map_err(|e| ConvertError::dataset(path, e))?;
        let task = named(b, "task").map_err(|e| ConvertError::dataset(path, e))?;
        let (Column::Float { values, .. }, Column::Text(names)) = (idx, task) else {
            return Err(ConvertError::dataset(
                path,
                "task_index must be integers and task strings",
            ));
        };
        pairs.extend(values.into_iter().map(|v| v as usize).zip(names));
    }
    pairs.sort();
    for (i, (ti, _)) in pairs.iter().enumerate() {
        if *ti != i {
            return Err(ConvertError::dataset(
                path,
                format!("task_index {i} is missing"),
            ));
        }
    }
    Ok(pairs.into_iter().map(|(_, t)| t).collect())
}

/// Column `name` of a batch, decoded.
pub fn named(b: &RecordBatch, name: &str) -> Result<Column, String> {
    let a = b.column_by_name(name).ok_or(format!("no column {name}"))?;
    column_of(a.as_ref()).map_err(|e| format!("column {name}: {e}"))
}

impl Dataset {
    /// Opens `root`, refusing versions other than v3.x.
    pub fn open(root: &Path) -> Result<Dataset, ConvertError> {
        let info_path = root.join("meta/info.json");
        let bytes = std::fs::read(&info_path).map_err(|e| ConvertError::io(&info_path, e))?;
        let info: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| ConvertError::dataset(&info_path, format!("not JSON: {e}")))?;
        let version = info["codebase_version"].as_str().unwrap_or("");
        if !version.starts_with("v3.") {
            return Err(ConvertError::dataset(
                root,
                format!(
                    "codebase_version is {version:?}; only v3.x datasets are read (convert older ones with \
                     `python -m lerobot.scripts.convert_dataset_v21_to_v30`)"
                ),
            ));
        }
        let fps = info["fps"].as_u64().filter(|&f| f > 0).ok_or_else(|| {
            ConvertError::dataset(&info_path, "fps must be a positive whole number")
        })? as u32;
        let features = features_of(&info).map_err(|e| ConvertError::dataset(&info_path, e))?;
        let tasks = read_tasks(&root.join("meta/tasks.parquet"))?;
        let data_files = parquet_files(&root.join("data"))?;
        if data_files.is_empty() {
            return Err(ConvertError::dataset(root, "no data/*/*.parquet files"));
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            info,
            fps,
            features,
            tasks,
            data_files,
        })
    }

    /// Where each episode's frames of each video feature are, from the episodes metadata:
    /// by `episode_index`, then by feature, the MP4 (`video_path` filled in) and the episode's
    /// `from_timestamp` in it.
    pub fn video_places(
        &self,
    ) -> Result<BTreeMap<u64, BTreeMap<String, VideoPlace>>, ConvertError> {
        let keys: Vec<&str> = self
            .features
            .iter()
            .filter(|f| f.dtype == "video")
            .map(|f| f.name.as_str())
            .collect();
        let mut out: BTreeMap<u64, BTreeMap<String, VideoPlace>> = BTreeMap::new();
        if keys.is_empty() {
            return Ok(out);
        }
        for path in parquet_files(&self.root.join("meta/episodes"))? {
            let file = read_file(&path)?;
            let whole = arrow_select::concat::concat_batches(&file.schema, &file.batches)
                .map_err(|e| ConvertError::parquet(&path, e))?;
            let floats = |name: &str| -> Result<Vec<f64>, ConvertError> {
                match named(&whole, name) {
                    Ok(Column::Float { values, dim: 1 }) => Ok(values),
                    Ok(_) => Err(ConvertError::dataset(
                        &path,
                        format!("{name} is not a number per episode"),
                    )),
                    Err(e) => Err(ConvertError::dataset(&path, e)),
                }
            };
            let episodes = floats("episode_index")?;
            for key in &keys {
                let chunk = floats(&format!("videos/{key}/chunk_index"))?;
                let index = floats(&format!("videos/{key}/file_index"))?;
                let from = floats(&format!("videos/{key}/from_timestamp"))?;
                for (i, &e) in episodes.iter().enumerate() {
                    let file = self.root.join(crate::lerobot::layout::video_file(
                        key,
                        chunk[i] as u64,
                        index[i] as u64,
                    ));
                    out.entry(e as u64).or_default().insert(
                        key.to_string(),
                        VideoPlace {
                            file,
                            from_timestamp: from[i],
                        },
                    );
                }
            }
        }
        Ok(out)
    }

    /// The feature called `name`.
    pub fn feature(&self, name: &str) -> Option<&FeatureDef> {
        self.features.iter().find(|f| f.name == name)
    }

    /// Calls `f` with every episode, in file order, reading one data file at a time.
    pub fn for_each_episode(
        &self,
        f: &mut dyn FnMut(DatasetEpisode) -> Result<(), ConvertError>,
    ) -> Result<(), ConvertError> {
        let wanted: Vec<&FeatureDef> = self
            .features
            .iter()
            .filter(|f| f.dtype != "video")
            .collect();
        for path in &self.data_files {
            let file = read_file(path)?;
            // The reader hands a file over in several batches; one batch keeps columns whole.
            let whole = arrow_select::concat::concat_batches(&file.schema, &file.batches)
                .map_err(|e| ConvertError::parquet(path, e))?;
            let mut cols: BTreeMap<String, Column> = BTreeMap::new();
            for feat in &wanted {
                let c = named(&whole, &feat.name).map_err(|e| ConvertError::dataset(path, e))?;
                cols.insert(feat.name.clone(), c);
            }
            let Some(Column::Float { values: eps, .. }) = cols.get("episode_index") else {
                return Err(ConvertError::dataset(
                    path,
                    "no numeric episode_index column",
                ));
            };
            let eps: Vec<u64> = eps.iter().map(|&v| v as u64).collect();
            let mut start = 0;
            while start < eps.len() {
                let e = eps[start];
                let end = start + eps[start..].iter().take_while(|&&x| x == e).count();
                let mut columns = BTreeMap::new();
                for (name, c) in &cols {
                    columns.insert(name.clone(), slice(c, start, end));
                }
                let task = match columns.get("task_index") {
                    Some(Column::Float { values, .. }) => {
                        let ti = values[0] as usize;
                        self.tasks.get(ti).cloned().ok_or_else(|| {
                            ConvertError::dataset(
                                path,
                                format!("episode {e} uses task_index {ti}, beyond tasks.parquet"),
                            )
                        })?
                    }
                    _ => String::new(),
                };
                f(DatasetEpisode {
                    index: e,
                    task,
                    rows: end - start,
                    columns,
                })?;
                start = end;
            }
        }
        Ok(())
    }
}

fn slice(c: &Column, a: usize, b: usize) -> Column {
    match c {
        Column::Float { values, dim } => Column::Float {
            values: values[a * dim..b * dim].to_vec(),
            dim: *dim,
        },
        Column::Bool(v) => Column::Bool(v[a..b].to_vec()),
        Column::Image(v) => Column::Image(v[a..b].to_vec()),
        Column::Text(v) => Column::Text(v[a..b].to_vec()),
    }
}
