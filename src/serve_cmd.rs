//! `fowm serve`: the web application over this home's catalog.

use std::process::ExitCode;

use anyhow::Context;

use fowm_web::cli::ServeArgs;
use fowm_web::ServeOptions;

use crate::cli::Globals;

/// Serves until Ctrl-C.
pub fn run(g: &Globals, a: &ServeArgs) -> anyhow::Result<ExitCode> {
    let home = g.home()?;
    let curator = a
        .curator
        .clone()
        .or_else(|| std::env::var("USER").ok())
        .filter(|c| !c.trim().is_empty())
        .unwrap_or_else(|| "unknown".into());
    let opts = ServeOptions {
        bind: a.bind,
        read_only: a.read_only,
        token: a.token.clone(),
        curator,
    };
    fowm_web::serve(&home, &opts, |url| {
        eprintln!(
            "serving {} at {url}{} (Ctrl-C stops)",
            home.catalog(),
            if a.read_only { " read-only" } else { "" }
        );
    })
    .with_context(|| format!("serving the catalog at {}", home.catalog()))?;
    Ok(ExitCode::SUCCESS)
}
