//! Shared fixture: a throw-away home with a catalog (SQLite, or a fresh database on the test
//! PostgreSQL server) and helpers to write episode files.
#![allow(dead_code)]

use fowm_catalog::{AddReport, Catalog, Home, IngestItem, IngestOptions, Location, Query};
use fowm_schemas::EpisodeMeta;
use serde_json::{json, Value};

pub struct Fixture {
    pub dir: tempfile::TempDir,
    pub home: Home,
    pub cat: Catalog,
}

/// Defines test `NAME` twice, as `NAME::sqlite` and `NAME::postgres`: the body (a closure taking
/// the [`Fixture`]) runs once on each backend.
macro_rules! on_both {
    ($name:ident, $body:expr) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;

            #[test]
            fn sqlite() {
                ($body)($crate::common::Fixture::sqlite())
            }

            #[test]
            fn postgres() {
                ($body)($crate::common::Fixture::postgres())
            }
        }
    };
}

impl Fixture {
    /// A home with its own SQLite catalog.
    pub fn sqlite() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let home = Home::new(dir.path().join("home"));
        let cat = Catalog::create(&home).unwrap();
        Fixture { dir, home, cat }
    }

    /// A home whose catalog is a fresh database on the test PostgreSQL server.
    pub fn postgres() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let server = fowm_testkit::postgres::server();
        let db = server.create_database();
        let url = server.url(fowm_testkit::postgres::SUPERUSER, &db);
        let home = Home::new(dir.path().join("home")).with_location(Location::parse(&url).unwrap());
        let cat = Catalog::create(&home).unwrap();
        Fixture { dir, home, cat }
    }

    /// Writes `episodes/<name>.ep` and returns metadata for it: the minimal keys, overridden by
    /// `fields`.
    pub fn episode(&self, name: &str, fields: Value) -> IngestItem {
        let rel = format!("{name}.ep");
        let path = self.home.episodes_dir().join(&rel);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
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
