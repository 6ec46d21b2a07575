//! Success tables shaped like the paper's: one row per method (runs over seeds), one column per
//! number of online trials, each cell the mean ± std over the runs of the evaluation success
//! rate and the 95 % Wilson interval of all their episodes pooled, read from the catalog's evaluation episodes of finetuning runs (tagged `eval`, linked to
//! the run, with the trials seen in `extra.trials`: 0 is the model it started from).

use fowm_catalog::{Catalog, Query};

use crate::error::LearnError;
use crate::experiments::interval::Rate;
use crate::runs::evaluate::EVAL_TAG;

/// One cell: the mean and (population) std of the runs' success rates, in percent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Cell {
    /// Mean success, %.
    pub mean: f64,
    /// Std over the runs, % (0 for one run).
    pub std: f64,
    /// Runs that had an evaluation there.
    pub runs: usize,
    /// Evaluation episodes behind it, all runs.
    pub episodes: usize,
    /// All the runs' episodes pooled, with the 95 % interval of their success rate.
    pub pooled: Rate,
}

impl Cell {
    /// The cell of runs whose rates are `rates` (`None` for none).
    pub fn of(rates: &[Rate]) -> Option<Cell> {
        let pooled = Rate::of(
            rates.iter().map(|r| r.successes).sum(),
            rates.iter().map(|r| r.episodes).sum(),
        )?;
        let k = rates.len() as f64;
        let mean = rates.iter().map(|r| r.percent).sum::<f64>() / k;
        let var = rates
            .iter()
            .map(|r| (r.percent - mean).powi(2))
            .sum::<f64>()
            / k;
        Some(Cell {
            mean,
            std: var.sqrt(),
            runs: rates.len(),
            episodes: pooled.episodes,
            pooled,
        })
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TableRow {
    /// The method's label.
    pub label: String,
    /// Its runs (seeds).
    pub runs: Vec<String>,
    /// One cell per column; `None` where no run was evaluated after that many trials.
    pub cells: Vec<Option<Cell>>,
}

/// A run's evaluation successes of its episodes after `trials` online trials, if it was
/// evaluated there.
pub fn run_success(catalog: &Catalog, run: &str, trials: u32) -> Result<Option<Rate>, LearnError> {
    catalog.run(run)?;
    // Only episodes that ran to their end: one cut short by a stop is no trial of the model.
    let q = Query::parse(&format!("run={run} tag={EVAL_TAG} status=complete"))?;
    let (mut n, mut ok) = (0usize, 0usize);
    for id in catalog.query_ids(&q)? {
        let meta = catalog.get(&id)?.meta;
        let seen = meta.extra.get("trials").and_then(|v| v.as_u64());
        if seen == Some(trials as u64) {
            n += 1;
            ok += usize::from(meta.success == Some(true));
        }
    }
    Ok(Rate::of(ok, n))
}

/// The table for `rows` (label, runs) at `at` trials.
pub fn success_table(
    catalog: &Catalog,
    rows: &[(String, Vec<String>)],
    at: &[u32],
) -> Result<Vec<TableRow>, LearnError> {
    let mut out = Vec::with_capacity(rows.len());
    for (label, runs) in rows {
        let mut cells = Vec::with_capacity(at.len());
        for &t in at {
            let mut rates = Vec::new();
            for r in runs {
                rates.extend(run_success(catalog, r, t)?);
            }
            cells.push(Cell::of(&rates));
        }
        out.push(TableRow {
            label: label.clone(),
            runs: runs.clone(),
            cells,
        });
    }
    Ok(out)
}

/// The table as text: a header of trial counts, then `mean ± std [lo–hi]` per cell, the
/// bracket the pooled 95 % interval (`-` where none).
pub fn render(rows: &[TableRow], at: &[u32]) -> String {
    let width = rows
        .iter()
        .map(|r| r.label.chars().count())
        .max()
        .unwrap_or(0)
        .max("success (%) / trials".len());
    let mut s = format!("{:<width$}", "success (%) / trials");
    for t in at {
        s.push_str(&format!(" {t:>19}"));
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!("{:<width$}", r.label));
        for c in &r.cells {
            let text = match c {
                Some(c) => format!(
                    "{:.0} ± {:.0} [{:.0}–{:.0}]",
                    c.mean, c.std, c.pooled.lo, c.pooled.hi
                ),
                None => "-".to_string(),
            };
            s.push_str(&format!(" {text:>19}"));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_render_mean_and_std_and_gaps() {
        let rows = vec![TableRow {
            label: "ours".into(),
            runs: vec!["a".into(), "b".into()],
            cells: vec![
                Cell::of(&[Rate::of(8, 18).unwrap(), Rate::of(10, 18).unwrap()]),
                None,
            ],
        }];
        let text = render(&rows, &[0, 10]);
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].starts_with("success (%) / trials") && lines[0].ends_with("10"));
        assert!(
            lines[1].starts_with("ours") && lines[1].contains("50 ± 6 [34–66]"),
            "{text}"
        );
        assert!(lines[1].trim_end().ends_with('-'), "{text}");
    }
}
