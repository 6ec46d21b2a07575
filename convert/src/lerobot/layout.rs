//! Names and numbers of the v3.0 layout that every reader relies on: the version string, path
//! templates, rollover sizes, the default features, and the Arrow types each feature kind is
//! written with.

use std::path::PathBuf;
use std::sync::Arc;

use arrow_schema::{DataType, Field};

/// The only version written (every LeRobot release from 0.4 to 0.6 reads and writes it).
pub const CODEBASE_VERSION: &str = "v3.0";
/// Files per chunk folder.
pub const CHUNKS_SIZE: u64 = 1000;
/// Data and episodes parquet files roll over past this size.
pub const DATA_FILES_SIZE_MB: u64 = 100;
/// Video files roll over past this size.
pub const VIDEO_FILES_SIZE_MB: u64 = 200;
/// `data_path` template.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// `video_path` template.
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
/// The five columns every dataset has, with their dtypes.
pub const DEFAULT_FEATURES: [(&str, &str); 5] = [
    ("timestamp", "float32"),
    ("frame_index", "int64"),
    ("episode_index", "int64"),
    ("index", "int64"),
    ("task_index", "int64"),
];
/// Our export's manifest (beside LeRobot's meta files; LeRobot ignores it): what was exported
/// from where, so a second export of a grown subset appends only the new episodes.
pub const MANIFEST: &str = "meta/fowm_export.json";

/// `(chunk, file)` of the n-th file of a kind.
pub fn chunk_file(n: u64) -> (u64, u64) {
    (n / CHUNKS_SIZE, n % CHUNKS_SIZE)
}

/// `data/chunk-CCC/file-FFF.parquet`.
pub fn data_file(chunk: u64, file: u64) -> PathBuf {
    PathBuf::from(format!("data/chunk-{chunk:03}/file-{file:03}.parquet"))
}

/// `videos/KEY/chunk-CCC/file-FFF.mp4`.
pub fn video_file(key: &str, chunk: u64, file: u64) -> PathBuf {
    PathBuf::from(format!("videos/{key}/chunk-{chunk:03}/file-{file:03}.mp4"))
}

/// `meta/episodes/chunk-CCC/file-FFF.parquet`.
pub fn episodes_file(chunk: u64, file: u64) -> PathBuf {
    PathBuf::from(format!(
        "meta/episodes/chunk-{chunk:03}/file-{file:03}.parquet"
    ))
}

/// The Arrow field of an `image` feature: `struct<bytes: binary, path: string>`.
pub fn image_type() -> DataType {
    DataType::Struct(
        vec![
            Field::new("bytes", DataType::Binary, true),
            Field::new("path", DataType::Utf8, true),
        ]
        .into(),
    )
}

/// The Arrow type LeRobot writes for a numeric feature of `dtype` and `shape`; `None` for kinds
/// that are not plain numbers (images, video, strings) or shapes of more than one dimension.
pub fn numeric_type(dtype: &str, shape: &[usize]) -> Option<DataType> {
    let scalar = match dtype {
        "float32" => DataType::Float32,
        "float64" => DataType::Float64,
        "int64" => DataType::Int64,
        "int32" => DataType::Int32,
        "int16" => DataType::Int16,
        "int8" => DataType::Int8,
        "uint8" => DataType::UInt8,
        "bool" => DataType::Boolean,
        _ => return None,
    };
    match shape {
        [1] => Some(scalar),
        [n] => Some(DataType::FixedSizeList(
            Arc::new(Field::new("element", scalar, true)),
            *n as i32,
        )),
        _ => None,
    }
}
