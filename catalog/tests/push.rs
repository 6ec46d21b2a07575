//! Stations pushing to the lab catalog and training machines pulling subsets from it: what
//! arrives, what a second push does, conflicts, and pulls checked against frozen hashes.

use crate::common::Fixture;
use fowm_catalog::hash::file_hash;
use fowm_catalog::{CatalogError, PushOptions, Query};
use serde_json::json;

/// A station home with three finished episodes (one tagged) and one still recording.
fn station() -> Fixture {
    let mut s = Fixture::sqlite();
    let items = vec![
        s.episode("a", json!({"started_at": "2026-03-01T10:00:00Z"})),
        s.episode(
            "b",
            json!({"started_at": "2026-03-01T11:00:00Z", "success": false}),
        ),
        s.episode("sub/c", json!({"started_at": "2026-03-01T12:00:00Z"})),
        s.episode(
            "live",
            json!({"started_at": "2026-03-01T13:00:00Z", "status": "recording", "success": null}),
        ),
    ];
    let ids = s.add(items).ids;
    s.cat.tag(&ids[..1], &["checked".into()], &[]).unwrap();
    s
}

/// Pushes station `st` to `lab` as station `st1`, into the lab's episodes folder.
fn push(st: &Fixture, lab: &mut Fixture) -> fowm_catalog::Result<fowm_catalog::PushReport> {
    let opts = PushOptions {
        station: "st1".into(),
        files: lab.home.episodes_dir(),
        batch_size: 2,
    };
    st.cat.push_to(&mut lab.cat, &opts, &mut |_, _| {})
}

on_both!(
    a_push_copies_catalogues_and_a_second_changes_nothing,
    |mut lab: Fixture| {
        let st = station();
        let r = push(&st, &mut lab).unwrap();
        assert_eq!(r.pushed.len(), 3);
        assert_eq!(r.recording.len(), 1, "a live recording waits");
        assert_eq!((r.files_copied, r.already), (3, 0));
        let ids = lab.ids("station=st1");
        assert_eq!(ids, r.pushed);
        for id in &ids {
            let here = st.cat.get(id).unwrap();
            let there = lab.cat.get(id).unwrap();
            assert_eq!(there.station.as_deref(), Some("st1"));
            assert_eq!(there.meta.content_hash, here.meta.content_hash);
            assert_eq!(there.meta.file, format!("st1/{}", here.meta.file));
            let file = lab.cat.resolve_path(&there.meta.file);
            assert_eq!(Some(file_hash(&file).unwrap()), here.meta.content_hash);
            assert_eq!(there.tags, here.tags);
        }
        assert_eq!(lab.ids("tag=checked").len(), 1);
        assert!(lab.cat.verify(&mut |_, _| {}).unwrap().is_clean());

        let again = push(&st, &mut lab).unwrap();
        assert!(again.pushed.is_empty());
        assert_eq!((again.already, again.files_copied), (3, 0));
        assert_eq!(lab.ids("").len(), 3);

        // A tag added on the station afterwards still travels.
        let mut st = st;
        st.cat.tag(&ids[1..2], &["blurry".into()], &[]).unwrap();
        push(&st, &mut lab).unwrap();
        assert_eq!(lab.ids("tag=blurry"), ids[1..2]);
        assert_eq!(
            lab.cat
                .stats(&Query::all(), &[fowm_catalog::GroupKey::Station])
                .unwrap()[0]
                .group,
            vec![("station".to_string(), Some("st1".to_string()))]
        );
    }
);

on_both!(
    the_same_id_with_other_bytes_is_refused_naming_both,
    |mut lab: Fixture| {
        let st = station();
        let id = st.ids("")[0].clone();
        // The lab holds episode `id` already, with other bytes.
        let other = lab.episode("other", json!({ "id": id }));
        lab.add(vec![other]);
        let e = push(&st, &mut lab).unwrap_err();
        assert!(
            matches!(e, CatalogError::PushConflict { count: 1, .. }),
            "{e:?}"
        );
        let m = e.to_string();
        let ours = st.cat.get(&id).unwrap().meta.content_hash.unwrap();
        let theirs = lab.cat.get(&id).unwrap().meta.content_hash.unwrap();
        assert!(
            m.contains(&id) && m.contains(&ours) && m.contains(&theirs),
            "{m}"
        );
        assert!(m.contains("nothing was copied"), "{m}");
        assert!(!lab.home.episodes_dir().join("st1").exists());
        assert_eq!(lab.ids("").len(), 1);
    }
);

on_both!(
    a_pull_brings_a_subsets_files_checked_against_frozen_hashes,
    |mut lab: Fixture| {
        let st = station();
        push(&st, &mut lab).unwrap();
        lab.cat.create_subset("ok", "success=true").unwrap();
        let dest = lab.dir.path().join("pulled");
        let r = lab.cat.pull_subset("ok", &dest, &mut |_, _| {}).unwrap();
        assert_eq!((r.episodes, r.files_copied), (2, 2));
        for id in lab.ids("subset=ok") {
            let rec = lab.cat.get(&id).unwrap();
            assert_eq!(
                Some(file_hash(&dest.join(&rec.meta.file)).unwrap()),
                rec.meta.content_hash
            );
        }
        let again = lab.cat.pull_subset("ok", &dest, &mut |_, _| {}).unwrap();
        assert_eq!((again.files_copied, again.files_already_there), (0, 2));

        // A storage file that no longer has its frozen bytes is refused, and not copied.
        lab.cat.create_subset("all", "").unwrap();
        let failed = lab.ids("success=false")[0].clone();
        let stored = lab.cat.get(&failed).unwrap().meta.file;
        std::fs::write(lab.cat.resolve_path(&stored), b"damaged").unwrap();
        let e = lab
            .cat
            .pull_subset("all", &dest, &mut |_, _| {})
            .unwrap_err();
        assert!(matches!(e, CatalogError::Transfer(_)), "{e:?}");
        assert!(
            e.to_string().contains("changed after it was catalogued"),
            "{e}"
        );
        assert!(!dest.join(&stored).exists());
        let e = lab
            .cat
            .pull_subset("missing", &dest, &mut |_, _| {})
            .unwrap_err();
        assert!(matches!(e, CatalogError::NoSuchSubset(_)), "{e:?}");

        // A member catalogued with other bytes since the subset froze it (here the last one) is
        // refused before any file is copied.
        lab.cat.create_subset("late", "").unwrap();
        let last = lab.ids("subset=late").last().cloned().unwrap();
        let rec = lab.cat.get(&last).unwrap();
        std::fs::write(lab.cat.resolve_path(&rec.meta.file), b"re-recorded").unwrap();
        let mut meta = rec.meta.clone();
        meta.content_hash = None;
        lab.cat
            .add(
                vec![fowm_catalog::IngestItem {
                    origin: "re-recorded".into(),
                    meta,
                }],
                &Default::default(),
            )
            .unwrap();
        let fresh = lab.dir.path().join("pulled-late");
        let e = lab
            .cat
            .pull_subset("late", &fresh, &mut |_, _| {})
            .unwrap_err();
        assert!(e.to_string().contains("was frozen as"), "{e}");
        let copied = std::fs::read_dir(&fresh).map_or(0, |d| d.count());
        assert_eq!(copied, 0, "nothing copied before the refusal");
    }
);
