//! Ad-hoc SQL: read-only, and stopped at its time limit (a recursive CTE used to run forever).

use std::time::{Duration, Instant};

use crate::common::Fixture;
use fowm_catalog::sql::run_read_only;
use fowm_catalog::CatalogError;
use serde_json::json;

on_both!(
    a_runaway_statement_is_stopped_at_its_time_limit,
    |mut f: Fixture| {
        let item = f.episode("a", json!({}));
        f.add(vec![item]);
        let r = run_read_only(
            &f.home,
            "SELECT count(*) FROM episodes",
            Duration::from_secs(5),
        )
        .unwrap();
        assert_eq!(r.rows, vec![vec![json!(1)]]);
        let started = Instant::now();
        let e = run_read_only(
            &f.home,
            "WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n) SELECT max(i) FROM n",
            Duration::from_millis(300),
        )
        .unwrap_err();
        assert!(matches!(e, CatalogError::Timeout { .. }), "{e}");
        assert!(e.to_string().contains("--timeout"), "{e}");
        assert!(started.elapsed() < Duration::from_secs(10));
        let e = run_read_only(&f.home, "DELETE FROM episodes", Duration::from_secs(5)).unwrap_err();
        assert!(matches!(e, CatalogError::ReadOnly(_)), "{e}");
    }
);
