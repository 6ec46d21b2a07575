//! `verify`: missing, changed and orphan files are all reported; a clean catalog is clean.

use crate::common::Fixture;
use serde_json::json;

on_both!(verify_reports_each_kind_of_problem, |mut f: Fixture| {
    let items = vec![
        f.episode("a", json!({})),
        f.episode("b", json!({})),
        f.episode("c", json!({})),
    ];
    let ids = f.add(items).ids;
    let clean = f.cat.verify(&mut |_, _| {}).unwrap();
    assert!(clean.is_clean(), "{clean:?}");
    assert_eq!((clean.checked, clean.ok), (3, 3));

    let eps = f.home.episodes_dir();
    std::fs::remove_file(eps.join("a.ep")).unwrap();
    std::fs::write(eps.join("b.ep"), "tampered").unwrap();
    std::fs::create_dir_all(eps.join("old")).unwrap();
    std::fs::write(eps.join("old/stray.mcap"), "x").unwrap();
    std::fs::write(eps.join(".DS_Store"), "x").unwrap();

    let r = f.cat.verify(&mut |_, _| {}).unwrap();
    assert!(!r.is_clean());
    assert_eq!(r.ok, 1);
    assert_eq!(r.missing.len(), 1);
    assert_eq!(r.missing[0].id, ids[0]);
    assert_eq!(r.changed.len(), 1);
    assert_eq!(r.changed[0].id, ids[1]);
    assert_ne!(r.changed[0].expected, r.changed[0].actual);
    assert_eq!(
        r.orphans,
        vec![eps.join("old/stray.mcap")],
        "hidden files are not orphans"
    );
});

// A `recording` row is fine while its recorder holds the file's lock, and a failure once the
// recorder is gone (a crash nobody recovered): verify used to pass both as "unhashed".
on_both!(
    recording_rows_are_live_or_stale_by_their_lock,
    |mut f: Fixture| {
        let mut item = f.episode("live", json!({"status": "recording", "success": null}));
        // Still being written: the catalog takes it without a hash.
        item.meta.content_hash = None;
        f.add(vec![item]);
        let file = f.home.episodes_dir().join("live.ep");
        // Stand in for the recorder: hold the file's lock as it does.
        let fowm_catalog::ownership::Owner::Gone(held) =
            fowm_catalog::ownership::probe(&file).unwrap()
        else {
            panic!("nobody holds it yet")
        };
        // The lock is per open file: a probe from this same process sees it as another's.
        let r = f.cat.verify(&mut |_, _| {}).unwrap();
        assert!(r.is_clean(), "{r:?}");
        assert_eq!(r.recording.len(), 1);
        assert!(r.stale.is_empty() && r.unhashed.is_empty());

        drop(held);
        let r = f.cat.verify(&mut |_, _| {}).unwrap();
        assert!(!r.is_clean(), "a crashed recording fails verify");
        assert_eq!(r.stale.len(), 1);
        assert_eq!(r.stale[0].file, file);
        assert!(r.recording.is_empty());
    }
);
