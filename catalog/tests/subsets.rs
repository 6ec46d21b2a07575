//! Frozen subsets: later episodes never change them silently; refresh reports and applies.

use crate::common::Fixture;
use fowm_catalog::{CatalogError, IngestOptions};
use serde_json::json;

on_both!(
    base_and_diverse_stay_frozen_until_refreshed,
    |mut f: Fixture| {
        let items = vec![
            f.episode("bc1", json!({"started_at": "2026-03-01T10:00:00Z"})),
            f.episode(
                "bc2",
                json!({"started_at": "2026-03-01T11:00:00Z", "success": false}),
            ),
            f.episode(
                "tele1",
                json!({"source": "teleop", "started_at": "2026-03-01T12:00:00Z"}),
            ),
            f.episode("pick1", json!({"task": "pick"})),
        ];
        f.add(items);
        let base = f.cat.create_subset("base", "task=reach source=bc").unwrap();
        let diverse = f
            .cat
            .create_subset("diverse", "task=reach source=bc,teleop")
            .unwrap();
        assert_eq!(base.members.len(), 2);
        assert_eq!(diverse.members.len(), 3);
        let hash = base.subset.content_hash.clone();

        // New matching episodes arrive: the subset does not move.
        let more = vec![f.episode("bc3", json!({"started_at": "2026-03-02T10:00:00Z"}))];
        f.add(more);
        let again = f.cat.subset("base").unwrap();
        assert_eq!(again.members, base.members);
        assert_eq!(again.subset.content_hash, hash);
        assert_eq!(f.ids("subset=base").len(), 2);

        // A dry run reports without applying.
        let dry = f.cat.refresh_subset("base", true).unwrap();
        assert_eq!(dry.added.len(), 1);
        assert!(!dry.applied);
        assert_eq!(f.cat.subset("base").unwrap().subset.content_hash, hash);

        let r = f.cat.refresh_subset("base", false).unwrap();
        assert!(r.applied);
        assert_eq!(r.removed, Vec::<String>::new());
        let now = f.cat.subset("base").unwrap();
        assert_eq!(now.members.len(), 3);
        assert_eq!(now.subset.content_hash, r.new_hash);
        assert_ne!(r.new_hash, hash);
        assert!(now.subset.refreshed_at.is_some());

        // Refreshing again changes nothing.
        let same = f.cat.refresh_subset("base", false).unwrap();
        assert!(!same.applied && same.added.is_empty() && same.old_hash == same.new_hash);

        let d = f.cat.diff_subsets("base", "diverse").unwrap();
        assert_eq!(d.only_a.len(), 1, "bc3 is only in the refreshed base");
        assert_eq!(d.only_b.len(), 1, "tele1 is only in diverse");
        assert_eq!(d.common, 2);
    }
);

on_both!(
    subsets_notice_changed_and_missing_episodes,
    |mut f: Fixture| {
        let items = vec![f.episode("a", json!({})), f.episode("b", json!({}))];
        let ids = f.add(items).ids;
        let s = f.cat.create_subset("s", "").unwrap();
        assert!(s.changed.is_empty() && s.missing.is_empty());

        // The file of `a` is rewritten and re-added: same id, new hash.
        std::fs::write(f.home.episodes_dir().join("a.ep"), "rewritten").unwrap();
        let item = f.episode("a2", json!({"id": ids[0], "file": "a.ep"}));
        std::fs::write(f.home.episodes_dir().join("a.ep"), "rewritten").unwrap();
        f.cat.add(vec![item], &IngestOptions::default()).unwrap();
        let s = f.cat.subset("s").unwrap();
        assert_eq!(s.changed, vec![ids[0].clone()]);
        let r = f.cat.refresh_subset("s", true).unwrap();
        assert_eq!(r.changed, vec![ids[0].clone()]);
        assert_ne!(
            r.old_hash, r.new_hash,
            "the content hash covers file contents"
        );
    }
);

on_both!(subset_names_and_lifecycle, |mut f: Fixture| {
    let items = vec![f.episode("a", json!({}))];
    f.add(items);
    f.cat.create_subset("base", "task=reach").unwrap();
    assert!(matches!(
        f.cat.create_subset("base", "task=pick"),
        Err(CatalogError::SubsetExists(_))
    ));
    assert!(matches!(
        f.cat.create_subset("two words", ""),
        Err(CatalogError::BadName { .. })
    ));
    assert!(matches!(
        f.cat.create_subset("q", "colour=red"),
        Err(CatalogError::Query(_))
    ));
    let empty = f.cat.create_subset("none", "task=pick").unwrap();
    assert_eq!(empty.members.len(), 0);
    assert_eq!(f.cat.subsets().unwrap().len(), 2);
    f.cat.delete_subset("base").unwrap();
    assert!(matches!(
        f.cat.subset("base"),
        Err(CatalogError::NoSuchSubset(_))
    ));
    assert!(matches!(
        f.cat.delete_subset("base"),
        Err(CatalogError::NoSuchSubset(_))
    ));
    assert_eq!(f.ids("").len(), 1, "deleting a subset keeps its episodes");
});

on_both!(runs_record_the_subset_hash, |mut f: Fixture| {
    let items = vec![f.episode("a", json!({}))];
    f.add(items);
    let s = f.cat.create_subset("base", "task=reach").unwrap();
    let run = fowm_catalog::Run {
        name: "pre-1".into(),
        kind: fowm_catalog::RunKind::Pretrain,
        task: Some("reach".into()),
        config: Some("lr = 3e-4".into()),
        offline_subset: Some("base".into()),
        subset_hash: None,
        parent_run: None,
        created_at: String::new(),
        notes: None,
    };
    let made = f.cat.create_run(&run).unwrap();
    assert_eq!(
        made.subset_hash.as_deref(),
        Some(s.subset.content_hash.as_str())
    );
    assert!(matches!(
        f.cat.create_run(&run),
        Err(CatalogError::RunExists(_))
    ));
    let ck = f
        .cat
        .add_checkpoint("pre-1", 1000, "runs/pre-1/1000.safetensors", None, None)
        .unwrap();
    assert_eq!(ck.id, "pre-1@1000");
    assert_eq!(f.cat.checkpoints("pre-1").unwrap(), vec![ck]);
    assert!(f.cat.add_checkpoint("nope", 1, "x", None, None).is_err());
    let child = fowm_catalog::Run {
        name: "ft-1".into(),
        kind: fowm_catalog::RunKind::Finetune,
        parent_run: Some("pre-1".into()),
        offline_subset: None,
        ..run.clone()
    };
    f.cat.create_run(&child).unwrap();
    let orphan = fowm_catalog::Run {
        name: "ft-2".into(),
        parent_run: Some("missing".into()),
        ..child
    };
    assert!(matches!(
        f.cat.create_run(&orphan),
        Err(CatalogError::NoSuchRun(_))
    ));
    assert_eq!(f.cat.runs().unwrap().len(), 2);
});

on_both!(
    a_runs_held_out_split_is_recorded_replaced_and_shown_by_lineage,
    |mut f: Fixture| {
        let items = vec![f.episode("a", json!({}))];
        f.add(items);
        let run = fowm_catalog::Run {
            name: "pre-h".into(),
            kind: fowm_catalog::RunKind::Pretrain,
            task: Some("reach".into()),
            config: None,
            offline_subset: None,
            subset_hash: None,
            parent_run: None,
            created_at: String::new(),
            notes: None,
        };
        f.cat.create_run(&run).unwrap();
        // A run recorded without a split has none (not an empty one).
        assert_eq!(f.cat.holdout("pre-h").unwrap(), None);
        let h = fowm_catalog::Holdout {
            share: 0.1,
            episodes: vec!["b".into(), "a".into(), "a".into()],
        };
        f.cat.set_holdout("pre-h", &h).unwrap();
        let got = f.cat.holdout("pre-h").unwrap().unwrap();
        assert_eq!(
            (got.share, got.episodes),
            (0.1, vec!["a".to_string(), "b".into()])
        );
        // Replaced whole, in one transaction.
        f.cat
            .set_holdout(
                "pre-h",
                &fowm_catalog::Holdout {
                    share: 0.2,
                    episodes: vec!["c".into()],
                },
            )
            .unwrap();
        let l = f.cat.lineage("pre-h").unwrap();
        let shown = l.runs[0].holdout.clone().unwrap();
        assert_eq!((shown.share, shown.episodes), (0.2, vec!["c".to_string()]));
        // An unknown run and a share outside [0, 1) are refused.
        assert!(matches!(
            f.cat.holdout("nope"),
            Err(CatalogError::NoSuchRun(_))
        ));
        let bad = fowm_catalog::Holdout {
            share: 1.5,
            episodes: Vec::new(),
        };
        assert!(f.cat.set_holdout("pre-h", &bad).is_err());
        assert!(matches!(
            f.cat.set_holdout("nope", &bad),
            Err(CatalogError::NoSuchRun(_))
        ));
    }
);

on_both!(
    a_run_is_deleted_only_when_no_episode_or_run_refers_to_it,
    |mut f: Fixture| {
        let run = |name: &str, parent: Option<&str>| fowm_catalog::Run {
            name: name.into(),
            kind: fowm_catalog::RunKind::Pretrain,
            task: Some("reach".into()),
            config: None,
            offline_subset: None,
            subset_hash: None,
            parent_run: parent.map(str::to_string),
            created_at: String::new(),
            notes: None,
        };
        f.cat.create_run(&run("pre", None)).unwrap();
        f.cat.create_run(&run("ft", Some("pre"))).unwrap();
        f.cat.add_checkpoint("pre", 10, "a", None, None).unwrap();
        f.cat
            .set_holdout(
                "pre",
                &fowm_catalog::Holdout {
                    share: 0.1,
                    episodes: vec!["x".into()],
                },
            )
            .unwrap();
        let items = vec![f.episode("trial", json!({"run": "ft", "trial": 0}))];
        f.add(items);
        // A parent and a run with episodes stay, and say why.
        let parent = f.cat.delete_run("pre").unwrap_err();
        assert!(
            matches!(&parent, CatalogError::RunInUse { why, .. } if why.contains("1 runs name it")),
            "{parent}"
        );
        let recorded = f.cat.delete_run("ft").unwrap_err();
        assert!(
            matches!(&recorded, CatalogError::RunInUse { why, .. } if why.contains("1 episodes")),
            "{recorded}"
        );
        assert_eq!(f.cat.runs().unwrap().len(), 2);
        assert_eq!(f.cat.checkpoints("pre").unwrap().len(), 1);

        // A run nothing refers to goes with its checkpoints and split; its name is free again.
        f.cat.create_run(&run("lone", None)).unwrap();
        f.cat.add_checkpoint("lone", 5, "b", None, None).unwrap();
        f.cat
            .set_holdout(
                "lone",
                &fowm_catalog::Holdout {
                    share: 0.1,
                    episodes: vec!["x".into()],
                },
            )
            .unwrap();
        f.cat.delete_run("lone").unwrap();
        assert!(matches!(f.cat.run("lone"), Err(CatalogError::NoSuchRun(_))));
        assert!(f.cat.checkpoints("lone").unwrap().is_empty());
        f.cat.create_run(&run("lone", None)).unwrap();
        assert_eq!(f.cat.holdout("lone").unwrap(), None, "no split left behind");
        assert!(f.cat.checkpoints("lone").unwrap().is_empty());
        assert!(matches!(
            f.cat.delete_run("nope"),
            Err(CatalogError::NoSuchRun(_))
        ));
    }
);
