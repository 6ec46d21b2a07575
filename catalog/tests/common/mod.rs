//! Shared fixture: a throw-away home with a catalog and helpers to write episode files.
#![allow(dead_code)]

use fowm_catalog::{AddReport, Catalog, Home, IngestItem, IngestOptions, Query};
use fowm_schemas::EpisodeMeta;
use serde_json::{json, Value};

pub struct Fixture {
    pub dir: tempfile::TempDir,
    pub home: Home,
    pub cat: Catalog,
}

impl Fixture {
    pub fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let home = Home::new(dir.path().join("home"));
        let cat = Catalog::create(&home).unwrap();
        Fixture { dir, home, cat }
    }

    /// Writes `episodes/<name>.ep` and returns metadata for it: the minimal keys, overridden by
    /// `fields`.
    pub fn episode(&self, name: &str, fields: Value) -> IngestItem {
        let rel = format!("{name}.ep");
        let path = self.home.episodes_dir().join(&rel);
        std::fs::write(&path, format!("episode {name}")).unwrap();
        let mut v = json!({
            "task": "reach", "source": "bc", "variant": "base", "success": true,
            "length": 50, "fps": 10.0, "started_at": "2026-03-01T10:00:00Z", "file": rel,
        });
        for (k, val) in fields.as_object().unwrap() {
            v[k] = val.clone();
        }
        IngestItem {
            origin: format!("test episode {name}"),
            meta: serde_json::from_value::<EpisodeMeta>(v).unwrap(),
        }
    }

    pub fn add(&mut self, items: Vec<IngestItem>) -> AddReport {
        self.cat.add(items, &IngestOptions::default()).unwrap()
    }

    /// Ids matching `q`, in catalog order.
    pub fn ids(&self, q: &str) -> Vec<String> {
        self.cat.query_ids(&Query::parse(q).unwrap()).unwrap()
    }

    /// Episode ids by the name given to [`Fixture::episode`], for readable assertions.
    pub fn names(&self, q: &str) -> Vec<String> {
        self.cat
            .query(&Query::parse(q).unwrap(), None)
            .unwrap()
            .into_iter()
            .map(|r| r.file.trim_end_matches(".ep").to_string())
            .collect()
    }
}
