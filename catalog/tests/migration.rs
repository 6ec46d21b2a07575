//! Schema versions: older catalogs upgrade in one transaction, newer and foreign files are refused.

use fowm_catalog::migration::{self, CURRENT_VERSION};
use fowm_catalog::{Catalog, CatalogError, Home, Query};
use rusqlite::Connection;

/// A catalog exactly as schema version 1 wrote it, with two episodes.
fn v1_home() -> (tempfile::TempDir, Home) {
    let dir = tempfile::tempdir().unwrap();
    let home = Home::new(dir.path());
    std::fs::create_dir_all(home.episodes_dir()).unwrap();
    let conn = Connection::open(home.catalog_path().unwrap()).unwrap();
    migration::apply(&conn, 0, 1).unwrap();
    for (id, run) in [
        ("01ARZ3NDEKTSV4RRFFQ69G5FAV", Some("ft-1")),
        ("01ARZ3NDEKTSV4RRFFQ69G5FAW", None),
    ] {
        let meta = serde_json::json!({
            "id": id, "task": "reach", "source": "online", "variant": "base", "success": true,
            "length": 10, "fps": 10.0, "started_at": "2026-01-01T00:00:00.000000Z",
            "file": format!("{id}.mcap"), "run": run, "trial": run.map(|_| 4),
        });
        conn.execute(
            "INSERT INTO episodes (id, task, source, variant, status, success, return, length, fps, \
             duration_s, started_at, file, added_at) VALUES (?1, 'reach', 'online', 'base', \
             'complete', 1, NULL, 10, 10.0, 1.0, '2026-01-01T00:00:00.000000Z', ?2, \
             '2026-01-01T00:00:00.000000Z')",
            rusqlite::params![id, format!("{id}.mcap")],
        )
        .unwrap();
        conn.execute(
            "INSERT INTO episode_meta (seq, meta_json) VALUES (last_insert_rowid(), ?1)",
            [meta.to_string()],
        )
        .unwrap();
    }
    assert_eq!(migration::version(&conn).unwrap(), 1);
    (dir, home)
}

#[test]
fn older_catalog_is_upgraded_and_keeps_its_data() {
    let (_dir, home) = v1_home();
    let cat = Catalog::open(&home).unwrap();
    assert_eq!(cat.schema_version().unwrap(), CURRENT_VERSION);
    assert_eq!(cat.count(&Query::all()).unwrap(), 2);
    // Version 2 added the run link and filled it from the stored metadata.
    let ids = cat
        .query_ids(&Query::parse("run=ft-1 trial=4").unwrap())
        .unwrap();
    assert_eq!(ids.len(), 1);
    assert_eq!(ids[0], "01ARZ3NDEKTSV4RRFFQ69G5FAV");
    assert!(cat.runs().unwrap().is_empty());
    drop(cat);
    // Opening again is a no-op.
    assert_eq!(
        Catalog::open(&home).unwrap().schema_version().unwrap(),
        CURRENT_VERSION
    );
}

#[test]
fn a_failed_upgrade_changes_nothing() {
    let (_dir, home) = v1_home();
    {
        let conn = Connection::open(home.catalog_path().unwrap()).unwrap();
        // Someone made a table that step 2 wants to create.
        conn.execute_batch("CREATE TABLE runs (x)").unwrap();
    }
    let e = Catalog::open(&home).err().expect("upgrade must fail");
    match &e {
        CatalogError::Migration { from: 1, to: 2, .. } => {}
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("nothing was changed"));
    let conn = Connection::open(home.catalog_path().unwrap()).unwrap();
    assert_eq!(migration::version(&conn).unwrap(), 1);
    let cols: Vec<String> = conn
        .prepare("SELECT name FROM pragma_table_info('episodes')")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert!(
        !cols.contains(&"run".to_string()),
        "the ALTER TABLE was rolled back"
    );
}

#[test]
fn newer_catalog_is_refused_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let home = Home::new(dir.path());
    drop(Catalog::create(&home).unwrap());
    {
        let conn = Connection::open(home.catalog_path().unwrap()).unwrap();
        conn.pragma_update(None, "user_version", 99).unwrap();
        conn.pragma_update(None, "journal_mode", "delete").unwrap();
    }
    let before = std::fs::read(home.catalog_path().unwrap()).unwrap();
    let e = Catalog::open(&home).err().expect("must refuse");
    assert!(matches!(e, CatalogError::TooNew { found: 99, .. }), "{e}");
    assert!(e.to_string().contains("upgrade fowm"));
    assert!(matches!(
        Catalog::open_read_only_sqlite(home.catalog_path().unwrap()),
        Err(CatalogError::TooNew { .. })
    ));
    assert_eq!(std::fs::read(home.catalog_path().unwrap()).unwrap(), before);
}

#[test]
fn foreign_files_are_not_catalogs() {
    let dir = tempfile::tempdir().unwrap();
    let home = Home::new(dir.path());
    assert!(matches!(
        Catalog::open(&home),
        Err(CatalogError::NotFound(_))
    ));
    std::fs::write(
        home.catalog_path().unwrap(),
        "this is a text file, not SQLite, but long enough to have a header of sorts......",
    )
    .unwrap();
    let e = Catalog::open(&home).err().unwrap();
    assert!(matches!(e, CatalogError::NotACatalog(..)), "{e}");
    assert!(e.to_string().contains("catalog.sqlite"));
    std::fs::remove_file(home.catalog_path().unwrap()).unwrap();
    Connection::open(home.catalog_path().unwrap())
        .unwrap()
        .execute_batch("CREATE TABLE other (x)")
        .unwrap();
    assert!(matches!(
        Catalog::open(&home),
        Err(CatalogError::NotACatalog(..))
    ));
    assert!(matches!(
        Catalog::create(&home),
        Err(CatalogError::NotACatalog(..))
    ));
}
