//! The frame of every page: title, navigation, the read-only banner, the stylesheet and the one
//! small script (all served by this server: the pages work with no network at all).

use maud::{html, Markup, DOCTYPE};

/// A page titled `title` around `body`. `write` is the token forms carry, when the viewer may
/// write; `None` on read-only servers and error pages.
pub fn page(title: &str, write: Option<&Writing>, body: Markup) -> Markup {
    html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { (title) " · fowm" }
                link rel="stylesheet" href="/static/app.css";
                script src="/static/app.js" defer {}
            }
            body {
                nav {
                    a.brand href="/episodes" { "fowm" }
                    a href="/episodes" { "Episodes" }
                    a href="/subsets" { "Subsets" }
                    a href="/runs" { "Runs" }
                    @if write.is_none() { span.readonly { "read-only" } }
                }
                main { (body) }
            }
        }
    }
}

/// What a page needs to draw its forms: the token and the curator's default name.
#[derive(Debug, Clone)]
pub struct Writing {
    /// The token each form sends back.
    pub token: String,
    /// The name curation is recorded under unless changed.
    pub curator: String,
}

impl Writing {
    /// The hidden token field of a form.
    pub fn token_field(&self) -> Markup {
        html! { input type="hidden" name="token" value=(self.token); }
    }

    /// The curator's name field.
    pub fn curator_field(&self) -> Markup {
        html! {
            label.curator { "as " input type="text" name="curator" value=(self.curator) required maxlength="100" size="10"; }
        }
    }
}
