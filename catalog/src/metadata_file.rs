//! Metadata files, as `fowm catalog add --meta` reads them: a JSON object, a JSON array of
//! objects, or JSON lines (`.jsonl`), each object one episode's metadata. Each item is named by
//! its origin (`FILE`, `FILE[N]`, `FILE:LINE`), so a bad one is reported where it is.

use std::path::{Path, PathBuf};

use fowm_schemas::EpisodeMeta;

use crate::error::CatalogError;
use crate::home::normalize;
use crate::ingest::IngestItem;

/// Reads `files` into items to ingest, in order. A relative episode path is made absolute
/// against its metadata file's folder (the catalog would read it as relative to the episodes
/// folder).
pub fn read_metadata_files(files: &[PathBuf]) -> Result<Vec<IngestItem>, CatalogError> {
    let mut items = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(f).map_err(|source| CatalogError::Io {
            path: f.clone(),
            source,
        })?;
        let base = f.parent().unwrap_or(Path::new("."));
        let mut push = |origin: String, value: serde_json::Value| -> Result<(), CatalogError> {
            let mut meta: EpisodeMeta =
                serde_json::from_value(value).map_err(|e| CatalogError::MetadataFile {
                    origin: origin.clone(),
                    why: format!("not valid episode metadata: {e}"),
                })?;
            let p = Path::new(&meta.file);
            if p.is_relative() {
                meta.file = normalize(&base.join(p)).to_string_lossy().into_owned();
            }
            items.push(IngestItem { origin, meta });
            Ok(())
        };
        let not_json = |origin: String, e: serde_json::Error| CatalogError::MetadataFile {
            origin,
            why: format!("not JSON: {e}"),
        };
        if f.extension().is_some_and(|e| e == "jsonl") {
            for (n, line) in text.lines().enumerate() {
                if line.trim().is_empty() {
                    continue;
                }
                let origin = format!("{}:{}", f.display(), n + 1);
                let v = serde_json::from_str(line).map_err(|e| not_json(origin.clone(), e))?;
                push(origin, v)?;
            }
        } else {
            let v =
                serde_json::from_str(&text).map_err(|e| not_json(f.display().to_string(), e))?;
            match v {
                serde_json::Value::Array(list) => {
                    for (n, v) in list.into_iter().enumerate() {
                        push(format!("{}[{n}]", f.display()), v)?;
                    }
                }
                v => push(f.display().to_string(), v)?,
            }
        }
    }
    Ok(items)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_arrays_and_lines_are_read_and_bad_items_are_named_where_they_are() {
        let dir = tempfile::tempdir().unwrap();
        let one = r#"{"task": "reach", "source": "bc", "variant": "base", "length": 5,
            "fps": 10.0, "started_at": "2026-03-01T10:00:00Z", "file": "a.mcap"}"#;
        let obj = dir.path().join("one.json");
        std::fs::write(&obj, one).unwrap();
        let arr = dir.path().join("two.json");
        std::fs::write(&arr, format!("[{one}, {one}]")).unwrap();
        let lines = dir.path().join("three.jsonl");
        std::fs::write(
            &lines,
            format!("{}\n\n{}\n", one.replace('\n', ""), one.replace('\n', "")),
        )
        .unwrap();
        let items = read_metadata_files(&[obj.clone(), arr.clone(), lines.clone()]).unwrap();
        let origins: Vec<&str> = items.iter().map(|i| i.origin.as_str()).collect();
        let d = dir.path().display();
        assert_eq!(
            origins,
            [
                format!("{d}/one.json"),
                format!("{d}/two.json[0]"),
                format!("{d}/two.json[1]"),
                format!("{d}/three.jsonl:1"),
                format!("{d}/three.jsonl:3"),
            ]
        );
        assert_eq!(
            items[0].meta.file,
            format!("{d}/a.mcap"),
            "relative to the file"
        );

        std::fs::write(&lines, "{\"task\": 1}\nnot json\n").unwrap();
        let e = read_metadata_files(std::slice::from_ref(&lines))
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(&format!("{d}/three.jsonl:1: not valid episode metadata")),
            "{e}"
        );
        std::fs::write(&lines, "\nnot json\n").unwrap();
        let e = read_metadata_files(&[lines]).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{d}/three.jsonl:2: not JSON")),
            "{e}"
        );
    }
}
