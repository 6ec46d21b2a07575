//! The query language: every term kind, errors that name the bad term, and injection attempts.

use crate::common::Fixture;
use fowm_catalog::{CatalogError, Query};
use serde_json::json;

/// A catalog with a spread of episodes whose names say what they are.
fn fixture(mut f: Fixture) -> Fixture {
    let items = vec![
        f.episode("reach-bc-ok", json!({"return": 10.0, "length": 40, "operator": "ann", "started_at": "2026-01-01T08:00:00Z"})),
        f.episode("reach-bc-fail", json!({"success": false, "return": 0.0, "length": 60, "operator": "bo", "started_at": "2026-01-15T23:59:59Z"})),
        f.episode("reach-teleop", json!({"source": "teleop", "return": 5.5, "length": 80, "started_at": "2026-01-31T12:00:00Z"})),
        f.episode("pick-bc-distractor", json!({"task": "pick", "variant": "distractor", "length": 100, "started_at": "2026-02-01T00:00:00Z", "run": "ft-1", "trial": 3, "checkpoint": "ft-1@500"})),
        f.episode("kitchen-rec", json!({"task": "kitchen", "status": "recording", "success": null, "length": 5, "started_at": "2026-02-10T00:00:00Z", "operator": "O'Brien; DROP TABLE episodes; --"})),
    ];
    f.add(items);
    f
}

on_both!(equality_lists_and_exclusion, |f: Fixture| {
    let f = fixture(f);
    assert_eq!(
        f.names("task=reach"),
        ["reach-bc-ok", "reach-bc-fail", "reach-teleop"]
    );
    assert_eq!(
        f.names("task=pick,kitchen"),
        ["pick-bc-distractor", "kitchen-rec"]
    );
    assert_eq!(f.names("task=reach source=teleop"), ["reach-teleop"]);
    assert_eq!(
        f.names("-task=reach"),
        ["pick-bc-distractor", "kitchen-rec"]
    );
    assert_eq!(f.names("task!=reach,pick"), ["kitchen-rec"]);
    assert_eq!(f.names("variant=distractor"), ["pick-bc-distractor"]);
    assert_eq!(f.names("status=recording"), ["kitchen-rec"]);
    assert_eq!(f.names(""), f.names("  "));
    assert_eq!(f.names("").len(), 5);
});

on_both!(exclusion_keeps_unknown_values, |f: Fixture| {
    let f = fixture(f);
    // Three episodes have no operator; excluding ann must keep them.
    assert_eq!(f.names("-operator=ann").len(), 4);
    assert_eq!(f.names("operator=ann,bo"), ["reach-bc-ok", "reach-bc-fail"]);
});

on_both!(success_true_false_unknown, |f: Fixture| {
    let f = fixture(f);
    assert_eq!(f.names("success=false"), ["reach-bc-fail"]);
    assert_eq!(f.names("success=unknown"), ["kitchen-rec"]);
    assert_eq!(f.names("success=true").len(), 3);
    // "not successful" includes the unlabelled one.
    assert_eq!(f.names("-success=true"), ["reach-bc-fail", "kitchen-rec"]);
    assert!(Query::parse("success=maybe").is_err());
});

on_both!(numeric_comparisons, |f: Fixture| {
    let f = fixture(f);
    assert_eq!(
        f.names("length>=80"),
        ["reach-teleop", "pick-bc-distractor"]
    );
    assert_eq!(f.names("length>80"), ["pick-bc-distractor"]);
    assert_eq!(f.names("length<40"), ["kitchen-rec"]);
    assert_eq!(f.names("length<=40"), ["reach-bc-ok", "kitchen-rec"]);
    assert_eq!(f.names("length=40,60"), ["reach-bc-ok", "reach-bc-fail"]);
    assert_eq!(f.names("return>0.5 return<6"), ["reach-teleop"]);
    assert_eq!(
        f.names("duration>=8"),
        ["reach-teleop", "pick-bc-distractor"]
    );
    assert_eq!(f.names("trial=3"), ["pick-bc-distractor"]);
});

on_both!(date_ranges, |f: Fixture| {
    let f = fixture(f);
    assert_eq!(
        f.names("since=2026-02-01"),
        ["pick-bc-distractor", "kitchen-rec"]
    );
    // A bare date in `until` includes that whole day.
    assert_eq!(
        f.names("until=2026-01-15"),
        ["reach-bc-ok", "reach-bc-fail"]
    );
    assert_eq!(
        f.names("since=2026-01-02 until=2026-01-31"),
        ["reach-bc-fail", "reach-teleop"]
    );
    assert_eq!(f.names("started=2026-01-31"), ["reach-teleop"]);
    assert_eq!(
        f.names("started>2026-01-31"),
        ["pick-bc-distractor", "kitchen-rec"]
    );
    assert_eq!(f.names("started<2026-01-15T23:59:59Z"), ["reach-bc-ok"]);
    assert_eq!(f.names("until=2026-01-15T12:00:00+00:00"), ["reach-bc-ok"]);
});

on_both!(tags_subsets_runs, |f: Fixture| {
    let mut f = fixture(f);
    let all = f.ids("");
    f.cat.tag(&all[0..2], &["checked".into()], &[]).unwrap();
    f.cat.tag(&all[1..3], &["blurry".into()], &[]).unwrap();
    assert_eq!(f.names("tag=checked"), ["reach-bc-ok", "reach-bc-fail"]);
    assert_eq!(f.names("tag=checked,blurry").len(), 3);
    assert_eq!(f.names("tag=checked tag=blurry"), ["reach-bc-fail"]);
    assert_eq!(
        f.names("-tag=blurry"),
        ["reach-bc-ok", "pick-bc-distractor", "kitchen-rec"]
    );
    f.cat.create_subset("base", "task=reach source=bc").unwrap();
    assert_eq!(f.names("subset=base success=true"), ["reach-bc-ok"]);
    assert_eq!(f.names("run=ft-1"), ["pick-bc-distractor"]);
    assert_eq!(f.names("checkpoint=ft-1@500"), ["pick-bc-distractor"]);
    let id = &all[2];
    assert_eq!(f.names(&format!("id={id}")), ["reach-teleop"]);
});

on_both!(quoted_values_are_literal, |f: Fixture| {
    let f = fixture(f);
    assert_eq!(
        f.names(r#"operator="O'Brien; DROP TABLE episodes; --""#),
        ["kitchen-rec"]
    );
    // Quoted commas do not split the value.
    assert!(f.names(r#"operator="ann,bo""#).is_empty());
    assert_eq!(f.names(r#"task="reach" source='bc'"#).len(), 2);
});

on_both!(injection_attempts_are_data, |f: Fixture| {
    let f = fixture(f);
    let attempts = [
        "task=reach';DROP TABLE episodes;--",
        r#"task="reach' OR '1'='1""#,
        "task=reach)OR(1=1",
        r#"operator="x\" OR 1=1 --""#,
        "tag=x');DELETE FROM tags;--",
        "subset=a)UNION SELECT id FROM episodes--",
        "run=1;ATTACH DATABASE '/tmp/x' AS y",
    ];
    for q in attempts {
        // Each is either refused as a malformed term or taken as a literal value matching nothing.
        match Query::parse(q) {
            Ok(parsed) => {
                let ids = f.cat.query_ids(&parsed).unwrap();
                assert!(ids.is_empty(), "{q:?} matched {ids:?}");
            }
            Err(CatalogError::Query(_)) => {}
            Err(e) => panic!("{q:?}: {e}"),
        }
    }
    // Semicolons and balanced quotes are ordinary characters of a value.
    for q in [
        "task=reach;DROP",
        r#"task="reach'; DROP TABLE episodes; --""#,
    ] {
        assert!(Query::parse(q).is_ok(), "{q:?}");
        assert!(f.ids(q).is_empty());
    }
    // Comparison operands are numbers or dates, never text.
    assert!(Query::parse("length>=1 OR 1=1").is_err());
    assert!(Query::parse("length>=1;DROP").is_err());
    assert!(Query::parse("since=2026-01-01';--").is_err());
    assert_eq!(f.ids("").len(), 5, "the table is intact");
});

fn err(q: &str) -> String {
    match Query::parse(q) {
        Err(CatalogError::Query(m)) => m,
        other => panic!("{q:?} gave {other:?}"),
    }
}

#[test]
fn bad_terms_are_named() {
    let m = err("task=reach colour=red");
    assert!(
        m.contains("\"colour=red\"") && m.contains("unknown key \"colour\""),
        "{m}"
    );
    assert!(m.contains("valid keys: task, source, variant"), "{m}");
    let m = err("reach");
    assert!(m.contains("\"reach\"") && m.contains("key=value"), "{m}");
    assert!(err("task=").contains("empty value"));
    assert!(err("task=a,,b").contains("empty value"));
    assert!(err("=reach").contains("missing key"));
    assert!(err("task>=reach").contains("takes = or != only"));
    assert!(err("length>=ten").contains("needs a number"));
    assert!(err("length>=1,2").contains("one value"));
    assert!(err("source=human").contains("teleop, bc, rl, online, scripted"));
    assert!(err("status=done").contains("recording, complete"));
    assert!(err("since=last-week").contains("RFC 3339"));
    assert!(err("-since=2026-01-01").contains("since takes = only"));
    assert!(err("-task!=x").contains("leading '-'"));
    assert!(err("operator=\"ann").contains("unterminated"));
    assert!(err("id=42").contains("neither a ULID"));
}
