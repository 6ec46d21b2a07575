//! Import: LeRobot datasets become catalogued episode files, and exporting them again gives back
//! every value, whether the dataset came from us or from LeRobot's own writer.

use std::path::Path;

use arrow_array::RecordBatch;

use fowm_catalog::{Catalog, Home, Query};
use fowm_convert::lerobot::check;
use fowm_convert::lerobot::dataset::parquet_files;
use fowm_convert::lerobot::export::{export, ExportOptions};
use fowm_convert::lerobot::import::{import, ImportOptions};
use fowm_convert::lerobot::parquet_io::read_file;
use fowm_convert::Selection;
use fowm_schemas::Source;
use fowm_testkit::python::run_lerobot_python;

fn data(d: &Path) -> Vec<RecordBatch> {
    parquet_files(&d.join("data"))
        .unwrap()
        .iter()
        .flat_map(|f| read_file(f).unwrap().batches)
        .collect()
}

/// Every column of every row, printed, per column name.
fn cells(batches: &[RecordBatch]) -> Vec<(String, Vec<String>)> {
    let schema = batches[0].schema();
    schema
        .fields()
        .iter()
        .map(|f| {
            let vals = batches
                .iter()
                .flat_map(|b| {
                    let c = b.column_by_name(f.name()).unwrap().clone();
                    (0..b.num_rows()).map(move |r| format!("{:?}", c.slice(r, 1)))
                })
                .collect();
            (f.name().clone(), vals)
        })
        .collect()
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn our_export_imported_and_exported_again_is_the_same_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "kitchen", "base", 2, 6, 3, false);
    let catalog = Catalog::open(&home).unwrap();
    let first = tmp.path().join("first");
    export(
        &catalog,
        &Selection::Query("task=kitchen".into()),
        &ExportOptions::new(&first),
        &mut |_, _| {},
    )
    .unwrap();

    let other = Home::new(tmp.path().join("other"));
    let mut cat2 = Catalog::create(&other).unwrap();
    let rep = import(
        &mut cat2,
        &first,
        &ImportOptions {
            source: Source::Bc,
            task: "kitchen".into(),
            variant: "base".into(),
            operator: None,
        },
    )
    .unwrap();
    assert_eq!(rep.episodes.len(), 2);
    let rows = cat2
        .query(
            &Query::parse("task=kitchen source=bc status=complete").unwrap(),
            None,
        )
        .unwrap();
    assert_eq!(rows.len(), 2);
    assert!(
        cat2.verify(&mut |_, _| {}).unwrap().is_clean(),
        "imported files match their catalog rows"
    );

    let second = tmp.path().join("second");
    export(
        &cat2,
        &Selection::Query("task=kitchen".into()),
        &ExportOptions::new(&second),
        &mut |_, _| {},
    )
    .unwrap();
    assert!(check(&second).unwrap().ok());
    let (a, b) = (cells(&data(&first)), cells(&data(&second)));
    for ((name, va), (nb, vb)) in a.iter().zip(&b) {
        assert_eq!(name, nb);
        assert_eq!(va, vb, "column {name} differs after the round trip");
    }
    assert_eq!(a.len(), b.len());
    let (ia, ib) = (
        json(&first.join("meta/info.json")),
        json(&second.join("meta/info.json")),
    );
    assert_eq!(ia["features"], ib["features"], "names and shapes survive");
    assert_eq!(ia["robot_type"], ib["robot_type"]);
    assert_eq!(
        json(&first.join("meta/stats.json")),
        json(&second.join("meta/stats.json"))
    );
}

#[test]
fn a_dataset_written_by_lerobot_imports_with_every_value() {
    let tmp = tempfile::tempdir().unwrap();
    let theirs = tmp.path().join("theirs");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/make_lerobot_dataset.py");
    let o = run_lerobot_python(&[script.as_os_str(), theirs.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Our validator agrees with LeRobot's own writer.
    let r = check(&theirs).unwrap();
    assert!(r.ok(), "{:#?}", r.violations);

    let home = Home::new(tmp.path().join("home"));
    let mut catalog = Catalog::create(&home).unwrap();
    let rep = import(
        &mut catalog,
        &theirs,
        &ImportOptions {
            source: Source::Teleop,
            task: "cube".into(),
            variant: "base".into(),
            operator: Some("someone".into()),
        },
    )
    .unwrap();
    assert_eq!(
        rep.episodes.iter().map(|e| e.frames).collect::<Vec<_>>(),
        vec![6, 9, 4]
    );
    let rows = catalog
        .query(&Query::parse("task=cube source=teleop").unwrap(), None)
        .unwrap();
    assert_eq!(
        rows.iter().map(|r| r.success).collect::<Vec<_>>(),
        vec![Some(true), Some(false), Some(true)]
    );
    assert_eq!(
        rows.iter().map(|r| r.length).collect::<Vec<_>>(),
        vec![6, 9, 4]
    );
    let rec = catalog.get(&rows[1].id).unwrap();
    assert_eq!(rec.meta.extra["lerobot_task"], "push the cube");
    assert_eq!(rec.meta.fps, 10.0);

    let ours = tmp.path().join("ours");
    let mut opts = ExportOptions::new(&ours);
    opts.image_size = 32;
    export(
        &catalog,
        &Selection::Query("task=cube".into()),
        &opts,
        &mut |_, _| {},
    )
    .unwrap();
    assert!(check(&ours).unwrap().ok());
    let (a, b) = (cells(&data(&theirs)), cells(&data(&ours)));
    let get =
        |v: &[(String, Vec<String>)], n: &str| v.iter().find(|(k, _)| k == n).unwrap().1.clone();
    for col in [
        "observation.state",
        "action",
        "next.reward",
        "next.done",
        "next.success",
        "timestamp",
        "frame_index",
        "episode_index",
        "index",
        "task_index",
    ] {
        assert_eq!(get(&a, col), get(&b, col), "column {col}");
    }
    // Pixels: both hold PNGs of the same images (encoders may differ; the pixels may not).
    let imgs = |d: &Path| -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        for b in data(d) {
            match fowm_convert::lerobot::dataset::named(&b, "observation.images.wrist").unwrap() {
                fowm_convert::lerobot::dataset::Column::Image(v) => out.extend(
                    v.iter()
                        .map(|p| fowm_convert::image::decode(p).unwrap().data),
                ),
                other => panic!("{other:?}"),
            }
        }
        out
    };
    assert_eq!(imgs(&theirs), imgs(&ours));
    let (ti, oi) = (
        json(&theirs.join("meta/info.json")),
        json(&ours.join("meta/info.json")),
    );
    assert_eq!(
        ti["features"]["observation.state"],
        oi["features"]["observation.state"]
    );
    assert_eq!(ti["robot_type"], oi["robot_type"]);
    let tasks =
        fowm_convert::lerobot::dataset::read_tasks(&ours.join("meta/tasks.parquet")).unwrap();
    assert_eq!(tasks, vec!["pick the cube", "push the cube"]);
}

#[test]
fn a_declared_video_without_files_and_missing_actions_are_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "reach", "base", 1, 4, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let ds = tmp.path().join("ds");
    export(
        &catalog,
        &Selection::Query("task=reach".into()),
        &ExportOptions::new(&ds),
        &mut |_, _| {},
    )
    .unwrap();
    let info = ds.join("meta/info.json");
    let orig = std::fs::read(&info).unwrap();

    let mut v = json(&info);
    v["features"]["observation.images.side"] = serde_json::json!({"dtype": "video", "shape": [84, 84, 3], "names": ["height", "width", "channels"]});
    std::fs::write(&info, serde_json::to_vec(&v).unwrap()).unwrap();
    let mut cat = Catalog::create(&Home::new(tmp.path().join("other"))).unwrap();
    let opts = ImportOptions {
        source: Source::Bc,
        task: "reach".into(),
        variant: "base".into(),
        operator: None,
    };
    let e = import(&mut cat, &ds, &opts).unwrap_err().to_string();
    assert!(
        e.contains("observation.images.side") && e.contains("video"),
        "{e}"
    );

    let mut v: serde_json::Value = serde_json::from_slice(&orig).unwrap();
    v["features"].as_object_mut().unwrap().remove("action");
    std::fs::write(&info, serde_json::to_vec(&v).unwrap()).unwrap();
    let e = import(&mut cat, &ds, &opts).unwrap_err().to_string();
    // The validator names the column that no feature declares.
    assert!(
        e.contains("column action is not a feature") && e.contains("nothing was imported"),
        "{e}"
    );
    assert_eq!(
        cat.count(&Query::all()).unwrap(),
        0,
        "nothing half-imported"
    );
}
