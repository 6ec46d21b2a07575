//! What only the PostgreSQL backend has: schema versions kept in `fowm.fowm_catalog`, roles that
//! may only read, and passwords that come from a password file and never show in messages.

use crate::common::Fixture;
use fowm_catalog::migration::{self, CURRENT_VERSION};
use fowm_catalog::{Catalog, CatalogError, Home, Location, Query, Run, RunKind};
use fowm_testkit::postgres::{server, PASSWORD_GROUP, SUPERUSER};
use serde_json::json;

fn home_for(dir: &std::path::Path, url: &str) -> Home {
    Home::new(dir.join("home")).with_location(Location::parse(url).unwrap())
}

/// A database holding a catalog exactly as schema version 1 made it, with two episodes.
fn v1_database() -> (tempfile::TempDir, String, Home) {
    let dir = tempfile::tempdir().unwrap();
    let s = server();
    let db = s.create_database();
    let step1 = migration::STEPS[0].pg_sql;
    s.psql(
        &db,
        &format!(
            "CREATE SCHEMA fowm; SET search_path TO fowm; {step1} \
             UPDATE fowm_catalog SET version = 1, application_id = {};",
            migration::APPLICATION_ID
        ),
    )
    .unwrap();
    for (id, run) in [
        ("01ARZ3NDEKTSV4RRFFQ69G5FAV", "\"ft-1\""),
        ("01ARZ3NDEKTSV4RRFFQ69G5FAW", "null"),
    ] {
        let meta = format!(
            r#"{{"id": "{id}", "task": "reach", "source": "online", "variant": "base", "success": true, "length": 10, "fps": 10.0, "started_at": "2026-01-01T00:00:00.000000Z", "file": "{id}.mcap", "run": {run}, "trial": 4}}"#
        );
        s.psql(
            &db,
            &format!(
                "SET search_path TO fowm; \
                 WITH e AS (INSERT INTO episodes (id, task, source, variant, status, success, \
                 length, fps, duration_s, started_at, file, added_at) VALUES ('{id}', 'reach', \
                 'online', 'base', 'complete', 1, 10, 10.0, 1.0, '2026-01-01T00:00:00.000000Z', \
                 '{id}.mcap', '2026-01-01T00:00:00.000000Z') RETURNING seq) \
                 INSERT INTO episode_meta (seq, meta_json) SELECT seq, '{meta}' FROM e;"
            ),
        )
        .unwrap();
    }
    s.psql(
        &db,
        "INSERT INTO fowm.tags (tag, seq) SELECT 'blurry', seq FROM fowm.episodes \
         WHERE id = '01ARZ3NDEKTSV4RRFFQ69G5FAV'",
    )
    .unwrap();
    let home = home_for(dir.path(), &s.url(SUPERUSER, &db));
    (dir, db, home)
}

/// A pretraining run with nothing but its name.
fn pretrain_run(name: &str) -> Run {
    Run {
        name: name.into(),
        kind: RunKind::Pretrain,
        task: None,
        config: None,
        offline_subset: None,
        subset_hash: None,
        parent_run: None,
        created_at: String::new(),
        notes: None,
    }
}

#[test]
fn an_older_catalog_is_upgraded_in_place_and_keeps_its_data() {
    let (_dir, _db, home) = v1_database();
    let cat = Catalog::open(&home).unwrap();
    assert_eq!(cat.schema_version().unwrap(), CURRENT_VERSION);
    assert_eq!(cat.count(&Query::all()).unwrap(), 2);
    let ids = cat
        .query_ids(&Query::parse("run=ft-1 trial=4").unwrap())
        .unwrap();
    assert_eq!(ids, ["01ARZ3NDEKTSV4RRFFQ69G5FAV"]);
    // Tags from before step 5 are on the rows' tag lists, which tag queries read.
    let tagged = |q: &str| cat.query_ids(&Query::parse(q).unwrap()).unwrap();
    assert_eq!(tagged("tag=blurry"), ["01ARZ3NDEKTSV4RRFFQ69G5FAV"]);
    assert_eq!(tagged("-tag=blurry"), ["01ARZ3NDEKTSV4RRFFQ69G5FAW"]);
    drop(cat);
    assert_eq!(
        Catalog::open(&home).unwrap().schema_version().unwrap(),
        CURRENT_VERSION
    );
}

#[test]
fn tag_queries_follow_tags_whoever_writes_them() {
    let mut f = Fixture::postgres();
    let items = vec![f.episode("a", json!({})), f.episode("b", json!({}))];
    let ids = f.add(items).ids;
    let url = f.home.catalog().to_string();
    let db = url.rsplit('/').next().unwrap().to_string();
    let q = |f: &Fixture, text: &str| {
        let mut names = f.names(text);
        names.sort();
        names
    };
    f.cat
        .tag(&ids[..1], &["blurry".into(), "checked".into()], &[])
        .unwrap();
    assert_eq!(q(&f, "tag=blurry"), ["a"]);
    assert_eq!(q(&f, "tag=checked,other"), ["a"]);
    assert_eq!(q(&f, "-tag=blurry"), ["b"]);
    // Another client, with the server's default search path, writes the tags table directly.
    let s = server();
    s.psql(
        &db,
        &format!(
            "INSERT INTO fowm.tags (tag, seq) SELECT 'blurry', seq FROM fowm.episodes \
             WHERE id = '{}'; DELETE FROM fowm.tags WHERE tag = 'checked'; \
             UPDATE fowm.tags SET tag = 'sharp' WHERE tag = 'blurry' AND seq = \
             (SELECT seq FROM fowm.episodes WHERE id = '{}')",
            ids[1], ids[0]
        ),
    )
    .unwrap();
    assert_eq!(q(&f, "tag=blurry"), ["b"]);
    assert_eq!(q(&f, "tag=sharp"), ["a"]);
    assert!(q(&f, "tag=checked").is_empty());
    f.cat.tag(&ids, &[], &["blurry".into()]).unwrap();
    assert!(q(&f, "tag=blurry").is_empty());
    assert_eq!(q(&f, "-tag=blurry"), ["a", "b"]);
    let lists = s
        .psql(
            &db,
            "SELECT coalesce(array_to_string(tag_list, ','), '-') FROM fowm.episodes ORDER BY seq",
        )
        .unwrap();
    let lists: Vec<&str> = lists.lines().map(str::trim).collect();
    assert_eq!(lists, ["sharp", "-"], "every list equals its rows in tags");
}

#[test]
fn a_failed_upgrade_changes_nothing() {
    let (_dir, db, home) = v1_database();
    server()
        .psql(&db, "CREATE TABLE fowm.runs (x int)")
        .unwrap();
    let e = Catalog::open(&home).err().expect("upgrade must fail");
    assert!(
        matches!(e, CatalogError::Migration { from: 1, to: 2, .. }),
        "{e:?}"
    );
    assert!(e.to_string().contains("nothing was changed"), "{e}");
    let version = server()
        .psql(&db, "SELECT version FROM fowm.fowm_catalog")
        .unwrap();
    assert_eq!(version.trim(), "1");
    let cols = server()
        .psql(
            &db,
            "SELECT count(*) FROM information_schema.columns WHERE table_schema = 'fowm' \
             AND table_name = 'episodes' AND column_name = 'run'",
        )
        .unwrap();
    assert_eq!(cols.trim(), "0", "the ALTER TABLE was rolled back");
}

#[test]
fn a_newer_catalog_and_a_database_without_one_are_refused() {
    let f = Fixture::postgres();
    let url = f.home.catalog().to_string();
    let db = url.rsplit('/').next().unwrap().to_string();
    server()
        .psql(&db, "UPDATE fowm.fowm_catalog SET version = 99")
        .unwrap();
    let e = Catalog::open(&f.home).err().expect("must refuse");
    assert!(matches!(e, CatalogError::TooNew { found: 99, .. }), "{e}");

    let dir = tempfile::tempdir().unwrap();
    let empty = server().create_database();
    let home = home_for(dir.path(), &server().url(SUPERUSER, &empty));
    let e = Catalog::open(&home).err().expect("no catalog there");
    assert!(matches!(e, CatalogError::NoPgCatalog(_)), "{e}");
    assert!(e.to_string().contains("fowm catalog init"), "{e}");
    // Creating it twice is harmless.
    drop(Catalog::create(&home).unwrap());
    assert_eq!(
        Catalog::create(&home).unwrap().schema_version().unwrap(),
        CURRENT_VERSION
    );
}

#[test]
fn a_role_that_may_only_read_cannot_write_through_any_call() {
    let mut f = Fixture::postgres();
    let item = f.episode("a", json!({}));
    let id = f.add(vec![item]).ids[0].clone();
    f.cat.create_subset("base", "task=reach").unwrap();
    let db = f.home.catalog().to_string();
    let db = db.rsplit('/').next().unwrap().to_string();
    let reader = format!("reader_{db}");
    server()
        .psql(
            &db,
            &format!(
                "CREATE ROLE {reader} LOGIN; GRANT USAGE ON SCHEMA fowm TO {reader}; \
                 GRANT SELECT ON ALL TABLES IN SCHEMA fowm TO {reader};"
            ),
        )
        .unwrap();
    let home = home_for(f.dir.path(), &server().url(&reader, &db));
    let mut cat = Catalog::open(&home).unwrap();
    assert_eq!(
        cat.query_ids(&Query::all()).unwrap(),
        std::slice::from_ref(&id)
    );
    assert_eq!(
        cat.subset("base").unwrap().members,
        std::slice::from_ref(&id)
    );
    assert_eq!(cat.stats(&Query::all(), &[]).unwrap()[0].episodes, 1);
    let denied = |e: CatalogError| {
        assert!(
            matches!(&e, CatalogError::Postgres { code: Some(c), .. } if c == "42501"),
            "{e:?}"
        );
        assert!(e.to_string().contains("permission denied"), "{e}");
    };
    let item = f.episode("b", json!({}));
    denied(
        cat.add(vec![item], &Default::default())
            .expect_err("add must be refused"),
    );
    denied(
        cat.tag(std::slice::from_ref(&id), &["checked".into()], &[])
            .expect_err("tag must be refused"),
    );
    denied(
        cat.create_subset("other", "task=reach")
            .expect_err("subset must be refused"),
    );
    denied(
        cat.delete_subset("base")
            .expect_err("delete must be refused"),
    );
    let run = pretrain_run("r");
    denied(cat.create_run(&run).expect_err("run must be refused"));
    let sql = fowm_catalog::sql::run_read_only(
        &home,
        "SELECT count(*) FROM episodes",
        std::time::Duration::from_secs(5),
    )
    .unwrap();
    assert_eq!(sql.rows, vec![vec![json!(1)]]);
    // Nothing changed.
    assert_eq!(f.ids(""), [id]);
    assert!(f.cat.subsets().unwrap().len() == 1);
    assert!(f.cat.runs().unwrap().is_empty());
    assert!(f.cat.tags().unwrap().is_empty());
}

#[test]
fn a_station_role_with_the_documented_grants_writes_everything_it_needs() {
    let f = Fixture::postgres();
    let db = f.home.catalog().to_string();
    let db = db.rsplit('/').next().unwrap().to_string();
    let writer = format!("station_{db}");
    // Exactly the grants docs/lab-catalog.md gives a station or training machine.
    server()
        .psql(
            &db,
            &format!(
                "CREATE ROLE {writer} LOGIN; GRANT USAGE ON SCHEMA fowm TO {writer}; \
                 GRANT SELECT, INSERT, UPDATE, DELETE ON ALL TABLES IN SCHEMA fowm TO {writer}; \
                 GRANT USAGE ON ALL SEQUENCES IN SCHEMA fowm TO {writer};"
            ),
        )
        .unwrap();
    let home = home_for(f.dir.path(), &server().url(&writer, &db));
    let mut lab = Catalog::open(&home).unwrap();
    let items = vec![f.episode("a", json!({})), f.episode("b", json!({}))];
    let ids = lab.add(items, &Default::default()).unwrap().ids;
    let again = lab
        .add(vec![f.episode("a", json!({}))], &Default::default())
        .unwrap();
    assert_eq!((again.inserted, again.updated), (0, 1));
    lab.tag(&ids[..1], &["checked".into()], &[]).unwrap();
    assert_eq!(
        lab.query_ids(&Query::parse("tag=checked").unwrap())
            .unwrap(),
        ids[..1]
    );
    lab.tag(&ids[..1], &[], &["checked".into()]).unwrap();
    lab.create_subset("base", "task=reach").unwrap();
    lab.delete_subset("base").unwrap();
    let run = pretrain_run("r");
    lab.create_run(&run).unwrap();
    // And a station's push into it.
    let mut st = Fixture::sqlite();
    let item = st.episode("from-station", json!({}));
    st.add(vec![item]);
    let opts = fowm_catalog::PushOptions {
        station: "st1".into(),
        files: f.home.episodes_dir(),
        batch_size: 500,
    };
    let r = st.cat.push_to(&mut lab, &opts, &mut |_, _| {}).unwrap();
    assert_eq!(r.pushed.len(), 1);
    assert_eq!(lab.count(&Query::parse("station=st1").unwrap()).unwrap(), 1);
}

#[test]
fn the_password_comes_from_a_password_file_and_never_shows() {
    let f = Fixture::postgres();
    let db = f.home.catalog().to_string();
    let db = db.rsplit('/').next().unwrap().to_string();
    let user = format!("ann_{db}");
    let secret = "corr3ct-h0rse:batt3ry";
    server()
        .psql(
            &db,
            &format!(
                "CREATE ROLE {user} LOGIN PASSWORD '{secret}' IN ROLE {PASSWORD_GROUP}; \
                 GRANT USAGE ON SCHEMA fowm TO {user}; \
                 GRANT SELECT ON ALL TABLES IN SCHEMA fowm TO {user};"
            ),
        )
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let passfile = dir.path().join("pgpass");
    let url = format!(
        "{}&passfile={}",
        server().url(&user, &db),
        passfile.display()
    );
    // No password anywhere: refused by the server, and the message names the user, not a secret.
    let home = home_for(dir.path(), &url);
    let e = Catalog::open(&home).err().expect("needs a password");
    assert!(matches!(e, CatalogError::Connection(_)), "{e:?}");
    assert!(e.to_string().contains(&user), "{e}");
    // A wrong one: refused, and neither password is repeated.
    let write = |pw: &str| {
        use std::os::unix::fs::PermissionsExt;
        let escaped = pw.replace('\\', "\\\\").replace(':', "\\:");
        std::fs::write(&passfile, format!("localhost:*:{db}:{user}:{escaped}\n")).unwrap();
        std::fs::set_permissions(&passfile, std::fs::Permissions::from_mode(0o600)).unwrap();
    };
    write("wr0ng-guess");
    let e = Catalog::open(&home).err().expect("wrong password");
    let shown = format!("{e} {e:?}");
    assert!(!shown.contains("wr0ng-guess"), "{shown}");
    assert!(shown.contains("password authentication failed"), "{shown}");
    write(secret);
    let cat = Catalog::open(&home).unwrap();
    assert_eq!(cat.count(&Query::all()).unwrap(), 0);
    assert!(!cat.location().to_string().contains(secret));
    assert!(!format!("{:?}", cat.location()).contains(secret));
}

/// `sslmode` as libpq means it, against a server that takes TCP connections over TLS only.
#[test]
fn sslmode_means_what_it_means_to_libpq() {
    use fowm_testkit::postgres::tls_server;
    let s = tls_server();
    let db = s.create_database();
    let dir = tempfile::tempdir().unwrap();
    drop(Catalog::create(&home_for(dir.path(), &s.url(SUPERUSER, &db))).unwrap());
    let ca = s.certificate().display().to_string().replace('/', "%2F");
    let url = |host: &str, mode: &str, with_ca: bool| {
        let mut u = format!(
            "postgres://{SUPERUSER}@{host}:{}/{db}?sslmode={mode}",
            s.tcp_port()
        );
        if with_ca {
            u.push_str(&format!("&sslrootcert={ca}"));
        }
        u
    };
    let tls_in_use = |u: &str| {
        let r = fowm_catalog::sql::run_read_only(
            &home_for(dir.path(), u),
            "SELECT ssl FROM pg_stat_ssl WHERE pid = pg_backend_pid()",
            std::time::Duration::from_secs(5),
        )
        .unwrap_or_else(|e| panic!("{u}: {e}"));
        assert_eq!(r.rows, vec![vec![json!(true)]], "{u}");
    };
    // Encrypted without checks, or with the certificate checked against the authority (and the
    // host name for verify-full).
    tls_in_use(&url("localhost", "prefer", false));
    tls_in_use(&url("localhost", "require", false));
    tls_in_use(&url("127.0.0.1", "verify-ca", true));
    tls_in_use(&url("localhost", "verify-full", true));
    let refused = |u: &str, why: &str| {
        let e = Catalog::open(&home_for(dir.path(), u))
            .err()
            .unwrap_or_else(|| panic!("{u} connected"));
        assert!(matches!(e, CatalogError::Connection(_)), "{e:?}");
        assert!(e.to_string().to_lowercase().contains(why), "{u}: {e}");
    };
    // No TLS: this server refuses plain TCP.
    refused(&url("localhost", "disable", false), "no encryption");
    // A self-signed certificate is trusted only when named as the authority.
    refused(&url("localhost", "verify-full", false), "certificate");
    refused(&url("localhost", "verify-ca", false), "certificate");
    // verify-full also checks that the certificate names the host connected to.
    refused(&url("127.0.0.1", "verify-full", true), "certificate");
}
