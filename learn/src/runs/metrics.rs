//! A run's metrics: one CSV per kind of row (`train.csv`, `eval.csv`) for spreadsheets and
//! plotting tools, and every row in `metrics.jsonl` with its kind. Rows are appended and flushed
//! as they come, so a crashed run keeps what it logged; a resumed run first drops the rows past
//! the checkpoint it resumes from, so no step is counted twice.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::LearnError;

/// One row: its kind and its fields in column order.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// `train` or `eval` (names the CSV file).
    pub kind: &'static str,
    /// The update count the row belongs to.
    pub step: u64,
    /// Named values, in column order.
    pub fields: Vec<(&'static str, serde_json::Value)>,
}

/// The metric files of a run directory.
#[derive(Debug, Clone)]
pub struct Metrics {
    dir: PathBuf,
}

fn csv_value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) if s.contains([',', '"', '\n']) => {
            format!("\"{}\"", s.replace('"', "\"\""))
        }
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => String::new(),
        other => other.to_string(),
    }
}

impl Metrics {
    /// Metrics in `dir` (created when the first row is written).
    pub fn new(dir: &Path) -> Self {
        Metrics {
            dir: dir.to_path_buf(),
        }
    }

    /// The JSONL file.
    pub fn jsonl_path(&self) -> PathBuf {
        self.dir.join("metrics.jsonl")
    }

    /// The CSV file of `kind`.
    pub fn csv_path(&self, kind: &str) -> PathBuf {
        self.dir.join(format!("{kind}.csv"))
    }

    /// Appends `row` to both files.
    pub fn append(&self, row: &Row) -> Result<(), LearnError> {
        std::fs::create_dir_all(&self.dir).map_err(LearnError::io(&self.dir))?;
        let csv = self.csv_path(row.kind);
        let new = !csv.exists();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&csv)
            .map_err(LearnError::io(&csv))?;
        let mut text = String::new();
        if new {
            text.push_str("step");
            for (k, _) in &row.fields {
                text.push(',');
                text.push_str(k);
            }
            text.push('\n');
        }
        text.push_str(&row.step.to_string());
        for (_, v) in &row.fields {
            text.push(',');
            text.push_str(&csv_value(v));
        }
        text.push('\n');
        f.write_all(text.as_bytes()).map_err(LearnError::io(&csv))?;
        let mut obj = serde_json::Map::new();
        obj.insert("kind".into(), row.kind.into());
        obj.insert("step".into(), row.step.into());
        for (k, v) in &row.fields {
            obj.insert((*k).into(), v.clone());
        }
        let jl = self.jsonl_path();
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&jl)
            .map_err(LearnError::io(&jl))?;
        writeln!(f, "{}", serde_json::Value::Object(obj)).map_err(LearnError::io(&jl))?;
        Ok(())
    }

    /// Every row of `kind` as JSON objects, oldest first.
    pub fn rows(
        &self,
        kind: &str,
    ) -> Result<Vec<serde_json::Map<String, serde_json::Value>>, LearnError> {
        let jl = self.jsonl_path();
        let text = match std::fs::read_to_string(&jl) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(LearnError::io(&jl)(e)),
        };
        Ok(text
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Map<_, _>>(l).ok())
            .filter(|o| o.get("kind").and_then(|k| k.as_str()) == Some(kind))
            .collect())
    }

    /// Drops every row logged after `step` (a run resuming from its checkpoint at `step`). A
    /// torn last line (the crash hit mid-write) is dropped too.
    pub fn truncate_after(&self, step: u64) -> Result<(), LearnError> {
        let keep = |line: &str, step_of: &dyn Fn(&str) -> Option<u64>| {
            step_of(line).is_some_and(|s| s <= step)
        };
        let jl = self.jsonl_path();
        if let Ok(text) = std::fs::read_to_string(&jl) {
            let step_of = |l: &str| {
                serde_json::from_str::<serde_json::Value>(l)
                    .ok()
                    .and_then(|v| v.get("step").and_then(|s| s.as_u64()))
            };
            let kept: String = text
                .lines()
                .filter(|l| keep(l, &step_of))
                .map(|l| format!("{l}\n"))
                .collect();
            std::fs::write(&jl, kept).map_err(LearnError::io(&jl))?;
        }
        for kind in ["train", "eval"] {
            let csv = self.csv_path(kind);
            if let Ok(text) = std::fs::read_to_string(&csv) {
                let mut lines = text.lines();
                let mut kept = lines.next().map(|h| format!("{h}\n")).unwrap_or_default();
                let step_of = |l: &str| l.split(',').next().and_then(|s| s.parse::<u64>().ok());
                for l in lines.filter(|l| l.split(',').count() > 1 && keep(l, &step_of)) {
                    kept.push_str(l);
                    kept.push('\n');
                }
                std::fs::write(&csv, kept).map_err(LearnError::io(&csv))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_append_read_back_and_truncate_at_a_resume() {
        let dir = tempfile::tempdir().unwrap();
        let m = Metrics::new(dir.path());
        for step in [10, 20, 30] {
            m.append(&Row {
                kind: "train",
                step,
                fields: vec![
                    ("loss", (step as f64 / 10.0).into()),
                    ("note", "a,b".into()),
                ],
            })
            .unwrap();
        }
        let csv = std::fs::read_to_string(m.csv_path("train")).unwrap();
        assert_eq!(csv.lines().next(), Some("step,loss,note"));
        assert_eq!(csv.lines().nth(1), Some("10,1.0,\"a,b\""));
        // A crash mid-write leaves a torn line; resuming from step 20 drops it and step 30.
        std::fs::OpenOptions::new()
            .append(true)
            .open(m.jsonl_path())
            .unwrap()
            .write_all(b"{\"kind\":\"tr")
            .unwrap();
        m.truncate_after(20).unwrap();
        let rows = m.rows("train").unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1]["step"], 20);
        assert_eq!(
            std::fs::read_to_string(m.csv_path("train"))
                .unwrap()
                .lines()
                .count(),
            3
        );
    }
}
