//! Curation by a person: relabels carry human provenance, every change is logged, tags and
//! discards show in queries, and bad input changes nothing.

use crate::common::Fixture;
use fowm_catalog::{Change, Query};
use fowm_schemas::LabelProvenance;
use serde_json::json;

on_both!(relabel_tag_and_discard_are_logged, |mut f: Fixture| {
    let items = vec![
        f.episode("a", json!({"success": true, "label": {"by": "detector", "name": "reach-image", "version": "1.0.0"}})),
        f.episode("b", json!({"started_at": "2026-03-01T11:00:00Z"})),
    ];
    let report = f.add(items);
    let a = report.ids[0].clone();
    let b = report.ids[1].clone();

    // The detector said success; a person says it failed.
    let id = f
        .cat
        .curate(&a[..a.len() - 2], &Change::Label(Some(false)), "ada")
        .unwrap();
    assert_eq!(id, a);
    let rec = f.cat.get(&a).unwrap();
    assert_eq!(rec.meta.success, Some(false));
    match &rec.meta.label {
        Some(LabelProvenance::Human { operator, at }) => {
            assert_eq!(operator.as_deref(), Some("ada"));
            assert!(at.is_some(), "a relabel says when it was made");
        }
        other => panic!("expected a human label, got {other:?}"),
    }
    assert_eq!(f.names("success=false"), vec!["a"]);

    // Unknown is a label too.
    f.cat.curate(&a, &Change::Label(None), "ada").unwrap();
    assert_eq!(f.cat.get(&a).unwrap().meta.success, None);

    f.cat
        .curate(&b, &Change::AddTag("wobbly".into()), "bob")
        .unwrap();
    f.cat.curate(&b, &Change::Discard, "bob").unwrap();
    assert_eq!(f.cat.get(&b).unwrap().tags, vec!["discarded", "wobbly"]);
    assert_eq!(f.names("-tag=discarded"), vec!["a"]);
    let counts = f
        .cat
        .tags_matching(&Query::parse("tag=wobbly").unwrap())
        .unwrap();
    assert_eq!(
        counts,
        vec![("discarded".to_string(), 1), ("wobbly".to_string(), 1)]
    );
    f.cat.curate(&b, &Change::Restore, "bob").unwrap();
    f.cat
        .curate(&b, &Change::RemoveTag("wobbly".into()), "bob")
        .unwrap();
    assert!(f.cat.get(&b).unwrap().tags.is_empty());

    let log = f.cat.curation(&a).unwrap();
    let actions: Vec<_> = log
        .iter()
        .map(|e| (e.action.as_str(), e.value.as_deref(), e.curator.as_str()))
        .collect();
    assert_eq!(
        actions,
        vec![
            ("label", Some("false"), "ada"),
            ("label", Some("unknown"), "ada")
        ]
    );
    let log = f.cat.curation(&b).unwrap();
    let actions: Vec<_> = log.iter().map(|e| e.action.as_str()).collect();
    assert_eq!(actions, vec!["tag", "discard", "restore", "untag"]);

    // Bad input: nothing changes, nothing is logged.
    let err = f
        .cat
        .curate(&b, &Change::AddTag("no spaces".into()), "bob")
        .unwrap_err();
    assert!(err.to_string().contains("no spaces"), "{err}");
    let err = f
        .cat
        .curate(&b, &Change::Label(Some(true)), "")
        .unwrap_err();
    assert!(err.to_string().contains("curator"), "{err}");
    assert!(f
        .cat
        .curate("nosuchepisode", &Change::Discard, "bob")
        .is_err());
    assert_eq!(f.cat.curation(&b).unwrap().len(), 4);
    assert_eq!(f.cat.get(&b).unwrap().meta.success, Some(true));
});
