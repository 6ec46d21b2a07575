//! The subsets pages: every frozen subset with its query, size and hash; one subset's members
//! and their state today; and the difference between two.

use maud::{html, Markup};

use fowm_catalog::subset::SubsetDetail;
use fowm_catalog::{Subset, SubsetDiff};

use super::layout::{page, Writing};
use super::url_encode;

/// The list of subsets, with the diff form.
pub fn list(subsets: &[Subset], write: Option<&Writing>) -> Markup {
    let body = html! {
        h1 { "Subsets" }
        @if subsets.is_empty() {
            p { "No subsets yet. Run a query on the " a href="/episodes" { "episodes page" } " and freeze it." }
        } @else {
            table #subsets {
                thead { tr { th { "name" } th { "episodes" } th { "query" } th { "content hash" } th { "created" } th { "refreshed" } } }
                tbody {
                    @for s in subsets {
                        tr data-name=(s.name) {
                            td { a href={ "/subsets/" (url_encode(&s.name)) } { (s.name) } }
                            td.num { (s.episode_count) }
                            td { a href={ "/episodes?q=" (url_encode(&format!("subset={}", s.name))) } { code { (s.query) } } }
                            td { code { (s.content_hash.get(..19).unwrap_or(&s.content_hash)) "…" } }
                            td { (s.created_at) }
                            td { @if let Some(r) = &s.refreshed_at { (r) } }
                        }
                    }
                }
            }
            form.diff method="get" action="/subsets/diff" {
                "Compare "
                select name="a" { @for s in subsets { option { (s.name) } } }
                " with "
                select name="b" { @for (i, s) in subsets.iter().enumerate() { option selected[i == 1] { (s.name) } } }
                button type="submit" { "Diff" }
            }
        }
    };
    page("Subsets", write, body)
}

/// One subset.
pub fn detail(d: &SubsetDetail, write: Option<&Writing>) -> Markup {
    let s = &d.subset;
    let body = html! {
        h1 { "Subset " (s.name) }
        p { (s.episode_count) " episodes frozen from " code { (s.query) } ", hash " code { (s.content_hash) } }
        @if !d.missing.is_empty() { p.error { (d.missing.len()) " members are no longer in the catalog." } }
        @if !d.changed.is_empty() { p.error { (d.changed.len()) " members' files differ from the hash frozen." } }
        ol #members {
            @for id in &d.members {
                li {
                    a href={ "/episodes/" (id) } { (id) }
                    @if d.missing.contains(id) { " (missing)" }
                    @if d.changed.contains(id) { " (changed)" }
                }
            }
        }
    };
    page(&format!("Subset {}", s.name), write, body)
}

/// Two subsets compared.
pub fn diff(d: &SubsetDiff, write: Option<&Writing>) -> Markup {
    let body = html! {
        h1 { "Subset " (d.a) " against " (d.b) }
        p #diff-summary { (d.common) " in both, " (d.only_a.len()) " only in " (d.a) ", " (d.only_b.len()) " only in " (d.b) "." }
        div.columns {
            section { h2 { "only in " (d.a) } ul #only-a { @for id in &d.only_a { li { a href={ "/episodes/" (id) } { (id) } } } } }
            section { h2 { "only in " (d.b) } ul #only-b { @for id in &d.only_b { li { a href={ "/episodes/" (id) } { (id) } } } } }
        }
    };
    page("Subset diff", write, body)
}
