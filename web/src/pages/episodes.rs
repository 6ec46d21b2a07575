//! The episodes page: a query box taking the catalog's query language (its errors shown in
//! place), counts by task, source, variant, success and tag that narrow the query when clicked,
//! the matching episodes with a thumbnail each, and a form that freezes the query as a subset.

use maud::{html, Markup};

use fowm_catalog::{Catalog, EpisodeRow, GroupKey, Query};

use super::layout::{page, Writing};
use super::{narrowed, url_encode, PageError};

/// Episodes listed on one page at most.
pub const PAGE_ROWS: usize = 200;

/// One facet: a key and its values with counts among the matching episodes.
#[derive(Debug, Clone)]
pub struct Facet {
    /// The query key (`task`, `tag`, ...).
    pub key: &'static str,
    /// (value, episodes), most common first.
    pub values: Vec<(String, u64)>,
}

/// What the page shows for a query that parsed.
#[derive(Debug, Clone)]
pub struct Listing {
    /// Episodes matching, in all.
    pub total: u64,
    /// The first [`PAGE_ROWS`] of them.
    pub rows: Vec<EpisodeRow>,
    /// Counts by key.
    pub facets: Vec<Facet>,
}

/// Runs `q` against `cat`: the listing, or the catalog's own message for a query it refuses.
pub fn list(cat: &Catalog, q: &str) -> Result<Result<Listing, String>, PageError> {
    let query = match Query::parse(q) {
        Ok(query) => query,
        Err(e) => return Ok(Err(e.to_string())),
    };
    let total = cat.count(&query)?;
    let rows = cat.query(&query, Some(PAGE_ROWS))?;
    let mut facets = Vec::new();
    for (key, group) in [
        ("task", GroupKey::Task),
        ("source", GroupKey::Source),
        ("variant", GroupKey::Variant),
        ("success", GroupKey::Success),
    ] {
        let mut values: Vec<(String, u64)> = cat
            .stats(&query, &[group])?
            .into_iter()
            .map(|r| {
                let v = r.group.first().and_then(|(_, v)| v.clone());
                (v.unwrap_or_else(|| "unknown".into()), r.episodes)
            })
            .collect();
        values.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
        facets.push(Facet { key, values });
    }
    facets.push(Facet {
        key: "tag",
        values: cat.tags_matching(&query)?,
    });
    Ok(Ok(Listing {
        total,
        rows,
        facets,
    }))
}

fn success_text(s: Option<bool>) -> &'static str {
    match s {
        Some(true) => "yes",
        Some(false) => "no",
        None => "?",
    }
}

/// The page for query `q` and what it gave.
pub fn render(q: &str, result: &Result<Listing, String>, write: Option<&Writing>) -> Markup {
    let body = html! {
        h1 { "Episodes" }
        form.query method="get" action="/episodes" {
            input #q type="search" name="q" value=(q) size="60" placeholder="task=reach source=bc,teleop success=true since=2026-01-01" aria-label="query";
            button type="submit" { "Query" }
            a.help href="/episodes" { "clear" }
        }
        @match result {
            Err(message) => {
                p #query-error .error role="alert" { (message) }
            }
            Ok(listing) => {
                p #count {
                    (listing.total) " episode" @if listing.total != 1 { "s" } " match"
                    @if listing.total as usize > listing.rows.len() { "; the first " (listing.rows.len()) " are listed" }
                }
                div.facets {
                    @for facet in &listing.facets {
                        @if !facet.values.is_empty() {
                            section.facet data-key=(facet.key) {
                                h2 { (facet.key) }
                                ul {
                                    @for (value, n) in &facet.values {
                                        li {
                                            a.facet-value href={ "/episodes?q=" (url_encode(&narrowed(q, facet.key, value))) }
                                                data-value=(value) { (value) }
                                            " " span.n { (n) }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
                table #episodes {
                    thead { tr { th {} th { "id" } th { "task" } th { "source" } th { "variant" } th { "status" } th { "success" } th { "return" } th { "steps" } th { "started" } th { "run" } } }
                    tbody {
                        @for r in &listing.rows {
                            tr data-id=(r.id) {
                                td { a href={ "/episodes/" (r.id) } { img.thumb loading="lazy" alt="" src={ "/episodes/" (r.id) "/thumb" }; } }
                                td { a.id href={ "/episodes/" (r.id) } { (r.id) } }
                                td { (r.task) } td { (r.source) } td { (r.variant) } td { (r.status) }
                                td.success { (success_text(r.success)) }
                                td.num { @if let Some(x) = r.return_ { (format!("{x:.2}")) } }
                                td.num { (r.length) }
                                td { (r.started_at) }
                                td { @if let Some(run) = &r.run { a href={ "/runs/" (url_encode(run)) } { (run) } } }
                            }
                        }
                    }
                }
                @if let Some(w) = write {
                    form.subset method="post" action="/subsets" {
                        (w.token_field())
                        input type="hidden" name="query" value=(q);
                        label { "Freeze this query as subset " input #subset-name type="text" name="name" required maxlength="64" placeholder="base"; }
                        button #create-subset type="submit" { "Create subset" }
                    }
                }
            }
        }
    };
    page("Episodes", write, body)
}
