//! Adding metadata: validation before any write, hashing, and insert-or-update.

use crate::common::Fixture;
use fowm_catalog::{CatalogError, IngestOptions, MissingFiles, Query};
use serde_json::json;

on_both!(
    minimal_metadata_is_catalogued_with_its_hash,
    |mut f: Fixture| {
        let item = f.episode("a", json!({}));
        let r = f.add(vec![item]);
        assert_eq!((r.inserted, r.updated), (1, 0));
        let rec = f.cat.get(&r.ids[0]).unwrap();
        assert_eq!(
            rec.meta.file, "a.ep",
            "stored relative to the episodes folder"
        );
        assert!(rec.meta.content_hash.unwrap().starts_with("sha256:"));
        assert_eq!(rec.meta.id.unwrap().as_str(), r.ids[0]);
        // Unique prefixes resolve, case-insensitively.
        let prefix = r.ids[0][..10].to_ascii_lowercase();
        assert_eq!(f.cat.resolve_id(&prefix).unwrap(), r.ids[0]);
    }
);

on_both!(re_adding_updates_in_place, |mut f: Fixture| {
    let item = f.episode("a", json!({"success": false}));
    let id = f.add(vec![item]).ids.remove(0);
    // Same file without an id: the existing row is updated, its id kept.
    let again = f.episode("a", json!({"success": true}));
    let r = f.add(vec![again]);
    assert_eq!((r.inserted, r.updated), (0, 1));
    assert_eq!(r.ids, vec![id.clone()]);
    assert_eq!(f.cat.get(&id).unwrap().meta.success, Some(true));
    assert_eq!(f.cat.count(&Query::all()).unwrap(), 1);
});

on_both!(one_bad_item_rejects_the_whole_add, |mut f: Fixture| {
    let good = f.episode("good", json!({}));
    let mut bad = f.episode("bad", json!({}));
    bad.meta.fps = -1.0;
    let e = f
        .cat
        .add(vec![good.clone(), bad], &IngestOptions::default())
        .unwrap_err();
    assert!(e.to_string().contains("test episode bad"), "{e}");
    assert_eq!(
        f.cat.count(&Query::all()).unwrap(),
        0,
        "nothing was written"
    );

    let mut lying = f.episode("lying", json!({}));
    lying.meta.content_hash = Some(format!("sha256:{}", "0".repeat(64)));
    let e = f
        .cat
        .add(vec![good.clone(), lying], &IngestOptions::default())
        .unwrap_err();
    assert!(matches!(e, CatalogError::HashMismatch { .. }), "{e}");
    assert!(e.to_string().contains("lying.ep"));
    assert_eq!(f.cat.count(&Query::all()).unwrap(), 0);
});

on_both!(
    missing_files_are_refused_unless_allowed,
    |mut f: Fixture| {
        let mut item = f.episode("gone", json!({}));
        std::fs::remove_file(f.home.episodes_dir().join("gone.ep")).unwrap();
        let e = f
            .cat
            .add(vec![item.clone()], &IngestOptions::default())
            .unwrap_err();
        assert!(matches!(e, CatalogError::MissingFile { .. }), "{e}");
        assert!(e.to_string().contains("gone.ep"));
        let allow = IngestOptions {
            missing: MissingFiles::Allow,
            ..IngestOptions::default()
        };
        f.cat.add(vec![item.clone()], &allow).unwrap();
        assert_eq!(f.cat.verify(&mut |_, _| {}).unwrap().missing.len(), 1);
        // A recording episode's file may not exist yet.
        item.meta.status = fowm_schemas::EpisodeStatus::Recording;
        item.meta.file = "later.ep".into();
        f.cat.add(vec![item], &IngestOptions::default()).unwrap();
    }
);

on_both!(a_file_belongs_to_one_episode, |mut f: Fixture| {
    let a = f.episode("a", json!({}));
    f.add(vec![a]);
    let other = f.episode("a", json!({"id": "01ARZ3NDEKTSV4RRFFQ69G5FAV"}));
    let e = f
        .cat
        .add(vec![other], &IngestOptions::default())
        .unwrap_err();
    assert!(matches!(e, CatalogError::FileTaken { .. }), "{e}");
});

on_both!(
    files_outside_the_home_are_stored_absolute,
    |mut f: Fixture| {
        let outside = f.dir.path().join("elsewhere.ep");
        std::fs::write(&outside, "x").unwrap();
        let mut item = f.episode("x", json!({}));
        item.meta.file = outside.to_string_lossy().into_owned();
        let id = f.add(vec![item]).ids.remove(0);
        assert_eq!(f.cat.get(&id).unwrap().meta.file, outside.to_string_lossy());
        let r = f.cat.verify(&mut |_, _| {}).unwrap();
        assert_eq!(r.ok, 1);
        assert_eq!(r.orphans.len(), 1, "x.ep was written but not catalogued");
    }
);

on_both!(tags_add_and_remove, |mut f: Fixture| {
    let items = vec![f.episode("a", json!({})), f.episode("b", json!({}))];
    let ids = f.add(items).ids;
    let r = f
        .cat
        .tag(&ids, &["checked".into(), "demo".into()], &[])
        .unwrap();
    assert_eq!(r.added, 4);
    let r = f
        .cat
        .tag(&ids, &["checked".into()], &["demo".into()])
        .unwrap();
    assert_eq!((r.added, r.removed), (0, 2));
    assert_eq!(f.cat.tags().unwrap(), vec![("checked".to_string(), 2)]);
    assert_eq!(f.cat.get(&ids[0]).unwrap().tags, vec!["checked"]);
    assert!(f.cat.tag(&ids, &["has space".into()], &[]).is_err());
    assert!(matches!(
        f.cat.tag(&["ZZZ".into()], &["x".into()], &[]),
        Err(CatalogError::NoSuchEpisode(_))
    ));
});

on_both!(stats_group_and_rate, |mut f: Fixture| {
    let items = vec![
        f.episode("a", json!({"return": 2.0, "length": 10})),
        f.episode("b", json!({"success": false, "return": 0.0, "length": 30})),
        f.episode("c", json!({"source": "teleop", "return": 4.0})),
        f.episode("d", json!({"status": "recording", "success": null})),
    ];
    f.add(items);
    let rows = f
        .cat
        .stats(&Query::all(), &fowm_catalog::GroupKey::DEFAULT)
        .unwrap();
    assert_eq!(rows.len(), 2);
    let bc = &rows[0];
    assert_eq!(bc.group[1], ("source".to_string(), Some("bc".to_string())));
    assert_eq!((bc.episodes, bc.labelled, bc.successes), (3, 2, 1));
    assert_eq!(bc.success_rate, Some(0.5));
    assert_eq!(bc.mean_return, Some(1.0));
    assert_eq!(bc.total_duration_s, 1.0 + 3.0 + 5.0);
    let total = f
        .cat
        .stats(&Query::parse("success=true").unwrap(), &[])
        .unwrap();
    assert_eq!(total[0].episodes, 2);
});

// Two entries with one id (or one file) in a batch used to leave only the last row, silently.
on_both!(
    the_same_id_or_file_twice_in_one_batch_is_refused_naming_both,
    |mut f: Fixture| {
        let mut a = f.episode("a", json!({"id": "01ARZ3NDEKTSV4RRFFQ69G5FAV"}));
        a.origin = "meta.jsonl:1".into();
        let mut b = f.episode("b", json!({"id": "01ARZ3NDEKTSV4RRFFQ69G5FAV"}));
        b.origin = "meta.jsonl:2".into();
        let e = f
            .cat
            .add(vec![a, b], &IngestOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("01ARZ3NDEKTSV4RRFFQ69G5FAV")
                && e.contains("meta.jsonl:1")
                && e.contains("meta.jsonl:2"),
            "{e}"
        );
        let mut c = f.episode("c", json!({}));
        c.origin = "x.json".into();
        let mut d = c.clone();
        d.origin = "y.json".into();
        let e = f
            .cat
            .add(vec![c, d], &IngestOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.ep") && e.contains("x.json") && e.contains("y.json"),
            "{e}"
        );
        assert_eq!(f.cat.count(&fowm_catalog::Query::all()).unwrap(), 0);
    }
);

// A file outside the home's episodes folder is catalogued as external and reported so.
on_both!(
    a_file_outside_the_home_is_reported_external,
    |mut f: Fixture| {
        let outside = f.dir.path().join("elsewhere.ep");
        std::fs::write(&outside, "x").unwrap();
        let mut item = f.episode("inside", json!({}));
        let inside = item.clone();
        item.meta.file = outside.to_string_lossy().into_owned();
        item.meta.id = None;
        let r = f.add(vec![inside, item]);
        assert_eq!(r.external, vec![outside.to_string_lossy().into_owned()]);
    }
);
