//! Bad input is named, never silently converted: damaged and changed episode files (skipped only
//! when asked, and then listed), NaN in actions, and episodes that do not fit together.

use fowm_catalog::{Catalog, Home, IngestItem, IngestOptions};
use fowm_convert::lerobot::check;
use fowm_convert::lerobot::export::{export, ExportOptions};
use fowm_convert::{BufferOptions, ConvertError, ReplayBuffer, Selection};
use fowm_record::episode::EpisodeWriter;
use fowm_schemas::{EpisodeId, EpisodeMeta, EpisodeStatus, Source};

/// Replaces an episode's file with `bytes` and re-catalogues it (as if it had been written so).
fn replace_file(catalog: &mut Catalog, id: &str, bytes: &[u8]) -> std::path::PathBuf {
    let rec = catalog.get(id).unwrap();
    let path = catalog.resolve_path(&rec.meta.file);
    std::fs::write(&path, bytes).unwrap();
    let mut meta = rec.meta;
    meta.content_hash = None;
    catalog
        .add(
            vec![IngestItem {
                origin: "test".into(),
                meta,
            }],
            &IngestOptions::default(),
        )
        .unwrap();
    path
}

#[test]
fn damaged_files_are_named_and_skipped_only_when_asked() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let ids = crate::common::record(&home, "reach", "base", 4, 5, 0, false);
    let mut catalog = Catalog::open(&home).unwrap();
    let full =
        std::fs::read(catalog.resolve_path(&catalog.get(&ids[1]).unwrap().meta.file)).unwrap();
    let cut = replace_file(&mut catalog, &ids[1], &full[..full.len() / 2]);
    let junk = replace_file(&mut catalog, &ids[2], b"this is not an episode file");
    let sel = Selection::Query("task=reach".into());
    let out = tmp.path().join("ds");

    let e = export(&catalog, &sel, &ExportOptions::new(&out), &mut |_, _| {}).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains(&ids[1])
            && msg.contains(&cut.display().to_string())
            && msg.contains("cut off"),
        "{msg}"
    );
    assert!(!out.exists(), "a failed export leaves no dataset behind");

    let mut opts = ExportOptions::new(&out);
    opts.skip_bad = true;
    let rep = export(&catalog, &sel, &opts, &mut |_, _| {}).unwrap();
    let skipped: Vec<&str> = rep.skipped.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(skipped, vec![ids[1].as_str(), ids[2].as_str()]);
    assert!(
        rep.skipped[1].error.contains("not an MCAP episode file")
            && rep.skipped[1].error.contains(&junk.display().to_string())
    );
    assert_eq!(
        rep.exported
            .iter()
            .map(|e| e.id.clone())
            .collect::<Vec<_>>(),
        vec![ids[0].clone(), ids[3].clone()]
    );
    assert!(check(&out).unwrap().ok());

    let e = ReplayBuffer::from_selection(&catalog, &sel, &BufferOptions::new(None)).unwrap_err();
    assert!(e.to_string().contains(&ids[1]), "{e}");
    let (b, info) = ReplayBuffer::from_selection(
        &catalog,
        &sel,
        &BufferOptions {
            skip_bad: true,
            ..BufferOptions::new(None)
        },
    )
    .unwrap();
    assert_eq!(b.episodes.len(), 2);
    assert_eq!(
        info.skipped.iter().map(|s| s.0.clone()).collect::<Vec<_>>(),
        vec![ids[1].clone(), ids[2].clone()]
    );
}

#[test]
fn a_file_changed_behind_the_catalogs_back_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let ids = crate::common::record(&home, "reach", "base", 1, 4, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let path = catalog.resolve_path(&catalog.get(&ids[0]).unwrap().meta.file);
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xFF;
    std::fs::write(&path, bytes).unwrap();
    let e = export(
        &catalog,
        &Selection::Query("task=reach".into()),
        &ExportOptions::new(tmp.path().join("ds")),
        &mut |_, _| {},
    )
    .unwrap_err();
    assert!(matches!(e, ConvertError::Changed { .. }), "{e}");
    assert!(
        e.to_string().contains(&ids[0]) && e.to_string().contains("fowm catalog verify"),
        "{e}"
    );
}

#[test]
fn non_finite_actions_are_refused_with_episode_and_time() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let mut catalog = Catalog::create(&home).unwrap();
    let id = EpisodeId::generate();
    let file = format!("{id}.mcap");
    let path = catalog.episodes_dir().join(&file);
    let mut meta = EpisodeMeta {
        id: Some(id.clone()),
        ..EpisodeMeta::new("reach", Source::Teleop, "base", 5.0, file.clone())
    };
    let mut w = EpisodeWriter::create(&path, &meta, &[], &serde_json::json!({})).unwrap();
    let t0 = 1_700_000_000_000_000_000u64;
    for k in 0..4u64 {
        let t = t0 + k * 200_000_000;
        w.state_vector(k, &[k as f32, 1.0], t).unwrap();
        let a = if k == 2 { [0.5, f32::NAN] } else { [0.5, 0.1] };
        w.action(k, &a, false, false, t + 1_000).unwrap();
        w.given_reward(k + 1, 0.0, false, "test", t + 200_000_000)
            .unwrap();
    }
    w.state_vector(4, &[4.0, 1.0], t0 + 800_000_000).unwrap();
    meta.status = EpisodeStatus::Complete;
    meta.success = Some(false);
    meta.length = 4;
    w.finish(&meta).unwrap();
    catalog
        .add(
            vec![IngestItem {
                origin: "test".into(),
                meta,
            }],
            &IngestOptions::default(),
        )
        .unwrap();

    let sel = Selection::Query("task=reach".into());
    let e = export(
        &catalog,
        &sel,
        &ExportOptions::new(tmp.path().join("ds")),
        &mut |_, _| {},
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains(id.as_str())
            && msg.contains("action at step 2")
            && msg.contains("t = 0.400 s")
            && msg.contains("NaN"),
        "{msg}"
    );
    let e = ReplayBuffer::from_selection(&catalog, &sel, &BufferOptions::new(None)).unwrap_err();
    assert!(e.to_string().contains("action at step 2"), "{e}");
}

#[test]
fn episodes_that_do_not_fit_together_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let home = Home::new(tmp.path().join("home"));
    let reach = crate::common::record(&home, "reach", "base", 1, 3, 0, false);
    let pick = crate::common::record(&home, "pick", "base", 1, 3, 0, false);
    let catalog = Catalog::open(&home).unwrap();
    let sel = Selection::Query("task=reach,pick".into());
    let e = export(
        &catalog,
        &sel,
        &ExportOptions::new(tmp.path().join("ds")),
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(&pick[0])
            && e.contains(&reach[0])
            && e.contains("an action of 4 values, not the 2"),
        "{e}"
    );
    let e = ReplayBuffer::from_selection(&catalog, &sel, &BufferOptions::new(None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&pick[0]) && e.contains(&reach[0]) && e.contains("action of 4 values, not 2"),
        "{e}"
    );

    let mut opts = ExportOptions::new(tmp.path().join("ds2"));
    opts.cameras = Some(vec!["top".into()]);
    let e = export(
        &catalog,
        &Selection::Query("task=reach".into()),
        &opts,
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(&reach[0]) && e.contains("no camera \"top\"") && e.contains("front"),
        "{e}"
    );

    let mut opts = ExportOptions::new(tmp.path().join("ds3"));
    opts.fps = Some(30);
    let e = export(
        &catalog,
        &Selection::Query("task=reach".into()),
        &opts,
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--fps 30") && e.contains("5 Hz"), "{e}");
    let e = export(
        &catalog,
        &Selection::Query("task=kitchen".into()),
        &ExportOptions::new(tmp.path().join("ds4")),
        &mut |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("selects no episodes"), "{e}");
}
