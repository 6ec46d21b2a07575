//! LeRobot export: our validator passes our exports and names every trap of docs/lerobot-format.md
//! §8 in deliberately broken copies; LeRobot 0.6 itself loads our export offline and returns
//! exactly the values in the episode files; a grown subset is appended, not rewritten.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema};

use fowm_catalog::{Catalog, Home};
use fowm_convert::lerobot::export::{export, ExportMode, ExportOptions};
use fowm_convert::lerobot::parquet_io::{read_file, write_file};
use fowm_convert::lerobot::{check, CheckReport};
use fowm_convert::Selection;
use fowm_testkit::python::run_lerobot_python;

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

/// Rewrites a parquet file through `f(schema fields, columns)`.
fn edit_parquet(
    path: &Path,
    f: impl FnOnce(&mut Vec<Field>, &mut Vec<ArrayRef>),
    keep_metadata: bool,
) {
    let p = read_file(path).unwrap();
    assert_eq!(p.batches.len(), 1, "test files hold one batch");
    let b = &p.batches[0];
    let mut fields: Vec<Field> = b
        .schema()
        .fields()
        .iter()
        .map(|f| f.as_ref().clone())
        .collect();
    let mut cols: Vec<ArrayRef> = b.columns().to_vec();
    f(&mut fields, &mut cols);
    let mut schema = Schema::new(fields);
    if keep_metadata {
        schema = schema.with_metadata(b.schema().metadata().clone());
    }
    write_file(path, &RecordBatch::try_new(Arc::new(schema), cols).unwrap()).unwrap();
}

/// Two reach episodes recorded under `tmp/home` and exported to `tmp/sets/base`, which the
/// validator passes.
fn reach_export(tmp: &Path) -> std::path::PathBuf {
    let home = Home::new(tmp.join("home"));
    crate::common::record(&home, "reach", "base", 2, 6, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let base = tmp.join("sets/base");
    export(
        &catalog,
        &Selection::Query("task=reach".into()),
        &ExportOptions::new(&base),
        &mut |_, _| {},
    )
    .unwrap();
    assert!(check(&base).unwrap().ok());
    base
}

fn broken(base: &Path, name: &str, f: impl FnOnce(&Path)) -> CheckReport {
    let dir = base.parent().unwrap().join(name);
    crate::common::copy_dir(base, &dir);
    f(&dir);
    let r = check(&dir).unwrap();
    assert!(!r.ok(), "{name}: the validator found nothing wrong");
    r
}

#[test]
fn exports_pass_the_validator_and_lerobot_loads_the_same_values() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    // Real time: the pairing checked below is in rig time, which a faster clock would stretch
    // out of any scheduling delay.
    crate::common::record_at(&home, "kitchen", "base", 3, 8, 0, false, 1.0);
    let catalog = Catalog::open(&home).unwrap();
    let sel = Selection::Query("task=kitchen".into());
    let out = tmp.path().join("ds");
    let rep = export(&catalog, &sel, &ExportOptions::new(&out), &mut |_, _| {}).unwrap();
    assert_eq!(rep.mode, ExportMode::New);
    assert_eq!(rep.total_episodes, 3);
    for e in &rep.exported {
        // The recorder logs frames, then the policy acts: the pairing is within a control period.
        assert!(
            e.worst_alignment_ms >= 0.0 && e.worst_alignment_ms < 200.0,
            "{e:?}"
        );
    }
    let r = check(&out).unwrap();
    assert!(r.ok(), "{:#?}", r.violations);
    assert_eq!(
        r.images_decoded,
        2 * rep.total_frames,
        "two cameras, every row"
    );

    let exp = crate::common::expected(&catalog, &sel, 84);
    assert_eq!(
        exp["rows"].as_array().unwrap().len() as u64,
        rep.total_frames
    );
    assert_eq!(
        exp["rows"][0]["observation.environment_state"]
            .as_array()
            .map(Vec::len),
        Some(6),
        "kitchen's pot and sink: LeRobot is checked on them too"
    );
    let exp_path = tmp.path().join("expected.json");
    std::fs::write(&exp_path, serde_json::to_vec(&exp).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_lerobot.py");
    let o = run_lerobot_python(&[script.as_os_str(), out.as_os_str(), exp_path.as_os_str()]);
    assert!(
        o.status.success(),
        "LeRobot:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(
        o.stdout
            .split(|&b| b == b'\n')
            .rfind(|l| !l.is_empty())
            .unwrap(),
    )
    .unwrap();
    assert_eq!(v["lerobot"], "0.6.1");
    assert_eq!(v["rows"].as_u64(), Some(rep.total_frames));

    // The golden reference: the same frames written by LeRobot's own writer give the same
    // layout (info.json, every column type, statistics shapes, tasks) and the same values.
    let golden = tmp.path().join("golden");
    let diff = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/golden_diff.py");
    let o = run_lerobot_python(&[diff.as_os_str(), out.as_os_str(), golden.as_os_str()]);
    assert!(
        o.status.success(),
        "golden writer ({}):\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let last = o
        .stdout
        .split(|&b| b == b'\n')
        .rfind(|l| !l.is_empty())
        .unwrap()
        .to_vec();
    let diffs: Vec<String> = serde_json::from_slice(&last).unwrap();
    assert!(
        diffs.is_empty(),
        "ours differs from LeRobot's writer: {diffs:#?}"
    );
    assert!(
        check(&golden).unwrap().ok(),
        "our validator accepts LeRobot's own output"
    );

    // The comparison is real: one action changed in what we claim to have written is caught.
    let mut wrong = exp.clone();
    let a = wrong["rows"][3]["action"][0].as_f64().unwrap();
    wrong["rows"][3]["action"][0] = (a + 0.25).into();
    std::fs::write(&exp_path, serde_json::to_vec(&wrong).unwrap()).unwrap();
    let o = run_lerobot_python(&[script.as_os_str(), out.as_os_str(), exp_path.as_os_str()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("MISMATCH: row 3: action"),
        "{err}"
    );
}

#[test]
fn the_validator_names_every_trap() {
    let tmp = tempfile::tempdir().unwrap();
    let base = reach_export(tmp.path());
    let data = "data/chunk-000/file-000.parquet";

    // 1. tasks.parquet without the pandas index metadata.
    let r = broken(&base, "no-pandas", |d| {
        edit_parquet(&d.join("meta/tasks.parquet"), |_, _| {}, false)
    });
    assert!(r.has(8, "no pandas metadata"), "{:#?}", r.violations);

    // 2. A feature column missing from the data.
    let r = broken(&base, "missing-column", |d| {
        edit_parquet(
            &d.join(data),
            |f, c| {
                let i = f.iter().position(|x| x.name() == "next.reward").unwrap();
                f.remove(i);
                c.remove(i);
            },
            true,
        )
    });
    assert!(
        r.has(4, "column next.reward is missing"),
        "{:#?}",
        r.violations
    );

    // 3. index not the global row number; total_frames and total_episodes wrong.
    let r = broken(&base, "bad-index", |d| {
        edit_parquet(
            &d.join(data),
            |f, c| {
                let i = f.iter().position(|x| x.name() == "index").unwrap();
                let n = c[i].len() as i64;
                c[i] = Arc::new(Int64Array::from((1..=n).collect::<Vec<_>>()));
            },
            true,
        )
    });
    assert!(
        r.has(5, "index must equal the row number"),
        "{:#?}",
        r.violations
    );
    let r = broken(&base, "bad-totals", |d| {
        edit_json(&d.join("meta/info.json"), |v| {
            v["total_frames"] = (v["total_frames"].as_u64().unwrap() + 1).into();
            v["total_episodes"] = 5.into();
        })
    });
    assert!(r.has(5, "total_frames is"), "{:#?}", r.violations);
    assert!(r.has(5, "total_episodes is 5"), "{:#?}", r.violations);

    // 4. A shape [1] feature written as a 1-element list; an extra column.
    let r = broken(&base, "list-scalar", |d| {
        edit_parquet(
            &d.join(data),
            |f, c| {
                let i = f.iter().position(|x| x.name() == "next.reward").unwrap();
                let inner = Arc::new(Field::new("element", DataType::Float32, true));
                let vals = c[i].clone();
                c[i] = Arc::new(FixedSizeListArray::new(inner.clone(), 1, vals, None));
                f[i] = Field::new("next.reward", DataType::FixedSizeList(inner, 1), false);
            },
            true,
        )
    });
    assert!(r.has(4, "plain scalar column"), "{:#?}", r.violations);
    let r = broken(&base, "extra-column", |d| {
        edit_parquet(
            &d.join(data),
            |f, c| {
                let n = c[0].len();
                f.push(Field::new("observation.extra", DataType::Float32, false));
                c.push(Arc::new(Float32Array::from(vec![0.0f32; n])));
            },
            true,
        )
    });
    assert!(
        r.has(4, "column observation.extra is not a feature"),
        "{:#?}",
        r.violations
    );

    // 5. Video: an episode's from_timestamp off by one frame.
    let r = broken(&base, "video-offset", |d| {
        edit_json(&d.join("meta/info.json"), |v| {
            v["video_path"] =
                "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4".into();
            v["features"]["observation.images.wrist"] = serde_json::json!({"dtype": "video", "shape": [84, 84, 3], "names": ["height", "width", "channels"]});
        });
        std::fs::create_dir_all(d.join("videos/observation.images.wrist/chunk-000")).unwrap();
        std::fs::write(
            d.join("videos/observation.images.wrist/chunk-000/file-000.mp4"),
            b"placeholder",
        )
        .unwrap();
        edit_parquet(
            &d.join("meta/episodes/chunk-000/file-000.parquet"),
            |f, c| {
                let len = c[f.iter().position(|x| x.name() == "length").unwrap()].clone();
                let len = len
                    .as_any()
                    .downcast_ref::<Int64Array>()
                    .unwrap()
                    .values()
                    .to_vec();
                let mut from = Vec::new();
                let mut t = 0.0;
                for (e, l) in len.iter().enumerate() {
                    // Episode 1 claims to start one frame (0.2 s at 5 fps) late.
                    from.push(if e == 1 { t + 0.2 } else { t });
                    t += *l as f64 / 5.0;
                }
                let to: Vec<f64> = from
                    .iter()
                    .zip(&len)
                    .map(|(a, l)| a + *l as f64 / 5.0)
                    .collect();
                for (k, col) in [
                    (
                        "chunk_index",
                        Arc::new(Int64Array::from(vec![0i64; len.len()])) as ArrayRef,
                    ),
                    (
                        "file_index",
                        Arc::new(Int64Array::from(vec![0i64; len.len()])),
                    ),
                ] {
                    f.push(Field::new(
                        format!("videos/observation.images.wrist/{k}"),
                        DataType::Int64,
                        true,
                    ));
                    c.push(col);
                }
                for (k, v) in [("from_timestamp", from), ("to_timestamp", to)] {
                    f.push(Field::new(
                        format!("videos/observation.images.wrist/{k}"),
                        DataType::Float64,
                        true,
                    ));
                    c.push(Arc::new(arrow_array::Float64Array::from(v)));
                }
            },
            true,
        )
    });
    assert!(
        r.has(10, "episode 1: observation.images.wrist from_timestamp"),
        "{:#?}",
        r.violations
    );
    assert!(!r.has(10, "episode 0"), "{:#?}", r.violations);

    // 6. Image stats not shaped (3, 1, 1); quantiles missing.
    let r = broken(&base, "bad-stats", |d| {
        edit_json(&d.join("meta/stats.json"), |v| {
            v["observation.images.front"]["mean"] = serde_json::json!([0.5, 0.5, 0.5]);
            v["action"].as_object_mut().unwrap().remove("q01");
        })
    });
    assert!(
        r.has(
            11,
            "observation.images.front mean must have shape (3, 1, 1)"
        ),
        "{:#?}",
        r.violations
    );
    assert!(r.has(11, "action has no q01"), "{:#?}", r.violations);

    // 7. The old version string.
    let r = broken(&base, "v21", |d| {
        edit_json(&d.join("meta/info.json"), |v| {
            v["codebase_version"] = "v2.1".into()
        })
    });
    assert!(r.has(2, "must be \"v3.0\""), "{:#?}", r.violations);

    // Beyond the traps: a non-PNG image cell, a timestamp off the frame grid.
    let r = broken(&base, "timestamps", |d| {
        edit_parquet(
            &d.join(data),
            |f, c| {
                let i = f.iter().position(|x| x.name() == "timestamp").unwrap();
                let n = c[i].len();
                c[i] = Arc::new(Float32Array::from(
                    (0..n).map(|k| k as f32 * 0.21).collect::<Vec<_>>(),
                ));
            },
            true,
        )
    });
    assert!(r.has(6, "is not frame_index/fps"), "{:#?}", r.violations);
}

#[test]
fn a_refreshed_subset_appends_only_its_new_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    crate::common::record(&home, "reach", "base", 2, 5, 0, false);
    let mut catalog = Catalog::open(&home).unwrap();
    catalog.create_subset("base", "task=reach").unwrap();
    let sel = Selection::Subset("base".into());
    let out = tmp.path().join("ds");
    let first = export(&catalog, &sel, &ExportOptions::new(&out), &mut |_, _| {}).unwrap();
    assert_eq!(
        (first.mode.clone(), first.exported.len()),
        (ExportMode::New, 2)
    );
    let again = export(&catalog, &sel, &ExportOptions::new(&out), &mut |_, _| {}).unwrap();
    assert_eq!(again.mode, ExportMode::UpToDate);

    crate::common::record(&home, "reach", "base", 2, 5, 10, false);
    catalog.refresh_subset("base", false).unwrap();
    let grown = export(&catalog, &sel, &ExportOptions::new(&out), &mut |_, _| {}).unwrap();
    assert_eq!(grown.mode, ExportMode::Appended { kept: 2 });
    assert_eq!(
        grown.exported.len(),
        2,
        "only the new episodes are processed"
    );
    assert_eq!(grown.exported[0].episode_index, 2);
    assert_eq!(grown.total_episodes, 4);
    assert!(
        check(&out).unwrap().ok(),
        "{:#?}",
        check(&out).unwrap().violations
    );
    assert!(
        out.join("data/chunk-000/file-001.parquet").exists(),
        "new episodes go in a new data file"
    );

    // The appended dataset holds the same rows a fresh export does.
    let fresh = tmp.path().join("fresh");
    export(&catalog, &sel, &ExportOptions::new(&fresh), &mut |_, _| {}).unwrap();
    let rows = |d: &Path| -> Vec<RecordBatch> {
        fowm_convert::lerobot::dataset::parquet_files(&d.join("data"))
            .unwrap()
            .iter()
            .flat_map(|f| read_file(f).unwrap().batches)
            .collect()
    };
    let a = arrow_select_concat(&rows(&out));
    let b = arrow_select_concat(&rows(&fresh));
    assert_eq!(a, b);

    // A different image size cannot extend the dataset: it is rewritten, and says why.
    let mut o = ExportOptions::new(&out);
    o.image_size = 64;
    let re = export(&catalog, &sel, &o, &mut |_, _| {}).unwrap();
    match re.mode {
        ExportMode::Rewritten { reason } => assert!(
            reason.contains("image size changed from 84 to 64"),
            "{reason}"
        ),
        m => panic!("{m:?}"),
    }
    assert_eq!(re.exported.len(), 4);
    assert!(check(&out).unwrap().ok());
}

/// Every row of some batches as JSON-ish strings, for comparing two datasets' data.
fn arrow_select_concat(batches: &[RecordBatch]) -> Vec<String> {
    let mut out = Vec::new();
    for b in batches {
        for r in 0..b.num_rows() {
            let cells: Vec<String> = b
                .columns()
                .iter()
                .map(|c| format!("{:?}", c.slice(r, 1)))
                .collect();
            out.push(cells.join("|"));
        }
    }
    out
}

/// Rewrites the first cell of the image column `name` through `f`.
fn edit_first_image(d: &Path, name: &str, f: impl FnOnce(&mut Vec<u8>)) {
    use arrow_array::{Array, BinaryArray, StructArray};
    let data = d.join("data/chunk-000/file-000.parquet");
    edit_parquet(
        &data,
        |fields, cols| {
            let i = fields.iter().position(|x| x.name() == name).unwrap();
            let s = cols[i].as_any().downcast_ref::<StructArray>().unwrap();
            let bytes = s
                .column_by_name("bytes")
                .unwrap()
                .as_any()
                .downcast_ref::<BinaryArray>()
                .unwrap();
            let mut cells: Vec<Vec<u8>> =
                (0..bytes.len()).map(|k| bytes.value(k).to_vec()).collect();
            f(&mut cells[0]);
            let new_bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(cells));
            let DataType::Struct(sub) = s.data_type().clone() else {
                unreachable!()
            };
            let mut parts: Vec<ArrayRef> = s.columns().to_vec();
            let b = sub.iter().position(|x| x.name() == "bytes").unwrap();
            parts[b] = new_bytes;
            cols[i] = Arc::new(StructArray::new(sub, parts, s.nulls().cloned()));
        },
        true,
    );
}

/// `convert check` decodes every image (so a PNG whose pixel data fails its CRC is caught, not
/// only its header) and refuses NaN in numeric features; `import-lerobot` runs the same checks
/// and catalogues nothing from a dataset they reject (before, these imported and failed only at
/// export).
#[test]
fn check_decodes_every_image_refuses_nan_and_import_runs_it() {
    use fowm_convert::lerobot::import::{import, ImportOptions};
    let tmp = tempfile::tempdir().unwrap();
    let base = reach_export(tmp.path());
    let image = "observation.images.front";

    let bad_crc = broken(&base, "png-crc", |d| {
        edit_first_image(d, image, |png| {
            // Inside the first IDAT chunk's data: the header still reads.
            let at = png.windows(4).position(|w| w == b"IDAT").unwrap() + 8;
            png[at] ^= 0x55;
        })
    });
    assert!(bad_crc.has(9, "do not decode"), "{:#?}", bad_crc.violations);
    let not_png = broken(&base, "not-png", |d| {
        edit_first_image(d, image, |png| *png = b"GIF89a not a png".to_vec())
    });
    assert!(not_png.has(9, "not a PNG"), "{:#?}", not_png.violations);
    let nan = broken(&base, "nan-state", |d| {
        edit_parquet(
            &d.join("data/chunk-000/file-000.parquet"),
            |f, c| {
                use arrow_array::Array;
                let i = f
                    .iter()
                    .position(|x| x.name() == "observation.state")
                    .unwrap();
                let l = c[i].as_any().downcast_ref::<FixedSizeListArray>().unwrap();
                let vals = l.values().as_any().downcast_ref::<Float32Array>().unwrap();
                let mut v: Vec<f32> = vals.values().to_vec();
                v[3] = f32::NAN;
                let DataType::FixedSizeList(inner, n) = l.data_type().clone() else {
                    unreachable!()
                };
                c[i] = Arc::new(FixedSizeListArray::new(
                    inner,
                    n,
                    Arc::new(Float32Array::from(v)),
                    None,
                ));
            },
            true,
        )
    });
    assert!(nan.has(4, "holds NaN"), "{:#?}", nan.violations);
    let shape = broken(&base, "state-shape", |d| {
        edit_json(&d.join("meta/info.json"), |v| {
            v["features"]["observation.state"]["shape"] = serde_json::json!([99]);
            v["features"]["observation.state"]["names"] = serde_json::Value::Null;
        })
    });
    let totals = broken(&base, "totals", |d| {
        edit_json(&d.join("meta/info.json"), |v| {
            v["total_frames"] = (v["total_frames"].as_u64().unwrap() + 1).into();
        })
    });
    drop((bad_crc, not_png, nan, shape, totals));

    let opts = ImportOptions {
        source: fowm_schemas::Source::Bc,
        task: "reach".into(),
        variant: "base".into(),
        operator: None,
    };
    for name in ["png-crc", "not-png", "nan-state", "state-shape", "totals"] {
        let other = Home::new(tmp.path().join(format!("import-{name}")));
        let mut cat = Catalog::create(&other).unwrap();
        let e = import(&mut cat, &tmp.path().join("sets").join(name), &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("nothing was imported"), "{name}: {e}");
        assert_eq!(cat.count(&fowm_catalog::Query::all()).unwrap(), 0, "{name}");
        let files = std::fs::read_dir(other.episodes_dir()).unwrap().count();
        assert_eq!(files, 0, "{name}: no episode file written");
    }
    // The intact dataset still imports.
    let mut cat = Catalog::create(&Home::new(tmp.path().join("import-ok"))).unwrap();
    assert_eq!(import(&mut cat, &base, &opts).unwrap().episodes.len(), 2);
}
