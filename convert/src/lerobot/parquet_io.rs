//! Parquet files in and out: snappy-compressed, one row group per write (one per episode in data
//! files, as LeRobot writes them), written to a temporary name and renamed into place so a crash
//! never leaves half a file under a real name.

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::RecordBatch;
use arrow_schema::Schema;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;

use crate::ConvertError;

/// A parquet file being written: batches become row groups.
pub struct ParquetOut {
    path: PathBuf,
    tmp: PathBuf,
    w: ArrowWriter<File>,
    rows: u64,
}

impl ParquetOut {
    /// Starts `path` (parents created) with `schema`.
    pub fn create(path: &Path, schema: Arc<Schema>) -> Result<Self, ConvertError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| ConvertError::io(dir, e))?;
        }
        let tmp = path.with_extension("parquet.partial");
        let f = File::create(&tmp).map_err(|e| ConvertError::io(&tmp, e))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .set_max_row_group_row_count(None)
            .set_max_row_group_bytes(None)
            .build();
        let w = ArrowWriter::try_new(f, schema, Some(props))
            .map_err(|e| ConvertError::parquet(path, e))?;
        Ok(ParquetOut {
            path: path.to_path_buf(),
            tmp,
            w,
            rows: 0,
        })
    }

    /// Writes `batch` as one row group.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), ConvertError> {
        self.w
            .write(batch)
            .and_then(|_| self.w.flush())
            .map_err(|e| ConvertError::parquet(&self.path, e))?;
        self.rows += batch.num_rows() as u64;
        Ok(())
    }

    /// Bytes written so far (compressed row groups).
    pub fn bytes(&self) -> usize {
        self.w.bytes_written()
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Writes the footer, syncs, and renames the file into place.
    pub fn finish(self) -> Result<PathBuf, ConvertError> {
        let f = self
            .w
            .into_inner()
            .map_err(|e| ConvertError::parquet(&self.path, e))?;
        f.sync_all().map_err(|e| ConvertError::io(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| ConvertError::io(&self.path, e))?;
        Ok(self.path)
    }
}

/// Writes one batch as a whole file.
pub fn write_file(path: &Path, batch: &RecordBatch) -> Result<(), ConvertError> {
    let mut out = ParquetOut::create(path, batch.schema())?;
    out.write(batch)?;
    out.finish().map(drop)
}

/// A parquet file read back: its Arrow schema, key-value metadata, and every row group as a batch.
pub struct ParquetIn {
    /// The schema (with the metadata pyarrow and pandas put there).
    pub schema: Arc<Schema>,
    /// The file's key-value metadata.
    pub metadata: HashMap<String, String>,
    /// Row groups, in order.
    pub batches: Vec<RecordBatch>,
}

impl ParquetIn {
    /// Rows in all batches.
    pub fn rows(&self) -> usize {
        self.batches.iter().map(|b| b.num_rows()).sum()
    }
}

/// Reads `path` whole.
pub fn read_file(path: &Path) -> Result<ParquetIn, ConvertError> {
    let f = File::open(path).map_err(|e| ConvertError::io(path, e))?;
    let b =
        ParquetRecordBatchReaderBuilder::try_new(f).map_err(|e| ConvertError::parquet(path, e))?;
    let mut metadata: HashMap<String, String> = b
        .schema()
        .metadata()
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    if let Some(kv) = b.metadata().file_metadata().key_value_metadata() {
        for e in kv {
            if let Some(v) = &e.value {
                metadata.entry(e.key.clone()).or_insert_with(|| v.clone());
            }
        }
    }
    let schema = b.schema().clone();
    let reader = b
        .with_batch_size(1 << 16)
        .build()
        .map_err(|e| ConvertError::parquet(path, e))?;
    let batches = reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| ConvertError::parquet(path, e))?;
    Ok(ParquetIn {
        schema,
        metadata,
        batches,
    })
}
