//! The HTTP server: routes, handlers and start-up. Every catalog call runs on a blocking thread
//! (the catalog is synchronous); every request passes the read check first, and every write
//! handler the write check (see [`crate::access`]).

use std::net::SocketAddr;
use std::sync::Arc;

use axum::body::Body;
use axum::extract::{Form, Path as UrlPath, Query as UrlQuery, Request, State};
use axum::http::{header, HeaderMap, HeaderValue};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use axum::Router;
use maud::Markup;
use serde::Deserialize;

use fowm_catalog::{Catalog, Change, Home};

use crate::access::{Access, TOKEN_COOKIE};
use crate::pages::layout::Writing;
use crate::pages::{episode, episodes, runs, subsets, url_encode, PageError};
use crate::state::AppState;
use crate::WebError;

/// How to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Where to listen; loopback unless a token guards the server.
    pub bind: SocketAddr,
    /// Refuse every write.
    pub read_only: bool,
    /// The token; made at start when absent.
    pub token: Option<String>,
    /// The name curation is recorded under by default.
    pub curator: String,
}

type St = State<Arc<AppState>>;

async fn blocking<T: Send + 'static>(
    st: &Arc<AppState>,
    f: impl FnOnce(&AppState) -> Result<T, PageError> + Send + 'static,
) -> Result<T, PageError> {
    let st = st.clone();
    tokio::task::spawn_blocking(move || f(&st))
        .await
        .map_err(|e| PageError::internal(format!("a request handler failed: {e}")))?
}

/// A page from the catalog: `read` runs with the catalog on a blocking thread, then `render`
/// draws what it read, with the forms' writing details where writes are allowed.
async fn catalog_page<T: Send + 'static>(
    st: &Arc<AppState>,
    read: impl FnOnce(&mut Catalog) -> Result<T, PageError> + Send + 'static,
    render: impl FnOnce(&T, Option<&Writing>) -> Markup + Send + 'static,
) -> Result<Markup, PageError> {
    blocking(st, move |st| {
        let data = st.with_catalog(read)?;
        Ok(render(&data, writing(st).as_ref()))
    })
    .await
}

/// The forms' writing details, for a viewer who may write.
fn writing(st: &AppState) -> Option<Writing> {
    (!st.access.read_only()).then(|| Writing {
        token: st.access.token().to_string(),
        curator: st.curator.clone(),
    })
}

/// The query string's `token`, if any.
fn query_token(req: &Request) -> Option<String> {
    req.uri().query().and_then(|q| {
        q.split('&')
            .find_map(|kv| kv.strip_prefix("token=").map(str::to_string))
    })
}

/// Every request: the read check; a token in the query becomes a cookie and the address loses it.
async fn guard(State(st): St, req: Request, next: Next) -> Response {
    let qt = query_token(&req);
    if let Err(r) = st.access.check_read(req.headers(), qt.as_deref()) {
        return PageError::from(r).into_response();
    }
    if let Some(t) = qt {
        if st.access.is_token(&t) {
            let path = req.uri().path().to_string();
            let rest: Vec<&str> = req
                .uri()
                .query()
                .unwrap_or("")
                .split('&')
                .filter(|kv| !kv.starts_with("token=") && !kv.is_empty())
                .collect();
            let to = if rest.is_empty() {
                path
            } else {
                format!("{path}?{}", rest.join("&"))
            };
            let mut resp = Redirect::to(&to).into_response();
            let cookie = format!("{TOKEN_COOKIE}={t}; HttpOnly; SameSite=Strict; Path=/");
            if let Ok(v) = HeaderValue::from_str(&cookie) {
                resp.headers_mut().insert(header::SET_COOKIE, v);
            }
            return resp;
        }
    }
    let mut resp = next.run(req).await;
    let h = resp.headers_mut();
    h.insert(
        "x-content-type-options",
        HeaderValue::from_static("nosniff"),
    );
    h.insert("x-frame-options", HeaderValue::from_static("DENY"));
    h.insert("referrer-policy", HeaderValue::from_static("same-origin"));
    h.insert(
        "content-security-policy",
        HeaderValue::from_static("default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; frame-ancestors 'none'; form-action 'self'"),
    );
    resp
}

/// The application's routes over `state`.
pub fn router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/", get(|| async { Redirect::to("/episodes") }))
        .route(
            "/static/app.css",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
                    include_str!("assets/app.css"),
                )
            }),
        )
        .route(
            "/static/app.js",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
                    include_str!("assets/app.js"),
                )
            }),
        )
        .route("/episodes", get(episodes_page))
        .route("/episodes/{id}", get(episode_page))
        .route("/episodes/{id}/thumb", get(thumb))
        .route("/episodes/{id}/frame/{camera}/{step}", get(frame))
        .route("/episodes/{id}/label", post(relabel))
        .route("/episodes/{id}/tags", post(retag))
        .route("/episodes/{id}/discard", post(discard))
        .route("/subsets", get(subsets_page).post(create_subset))
        .route("/subsets/diff", get(subsets_diff))
        .route("/subsets/{name}", get(subset_page))
        .route("/runs", get(runs_page))
        .route("/runs/{name}", get(run_page))
        .route("/lineage/{target}", get(lineage_page))
        .route("/files/{*path}", get(file))
        .layer(middleware::from_fn_with_state(state.clone(), guard))
        .with_state(state)
}

#[derive(Deserialize)]
struct QueryParams {
    #[serde(default)]
    q: String,
}

async fn episodes_page(
    State(st): St,
    UrlQuery(p): UrlQuery<QueryParams>,
) -> Result<Markup, PageError> {
    let q = p.q.clone();
    catalog_page(
        &st,
        move |cat| episodes::list(cat, &p.q),
        move |listing, w| episodes::render(&q, listing, w),
    )
    .await
}

async fn episode_page(State(st): St, UrlPath(id): UrlPath<String>) -> Result<Markup, PageError> {
    blocking(&st, move |st| {
        let (rec, log) = st.with_catalog(|cat| {
            let rec = cat.get(&id)?;
            let full = rec
                .meta
                .id
                .as_ref()
                .map(|i| i.to_string())
                .unwrap_or(id.clone());
            Ok((rec, cat.curation(&full)?))
        })?;
        let t = st.timeline(&rec.meta.file).map_err(|e| e.message);
        Ok(episode::render(
            &rec,
            t.as_deref().map_err(Clone::clone),
            &log,
            writing(st).as_ref(),
        ))
    })
    .await
}

fn jpeg(bytes: Vec<u8>) -> Response {
    (
        [
            (header::CONTENT_TYPE, "image/jpeg"),
            (header::CACHE_CONTROL, "private, max-age=300"),
        ],
        bytes,
    )
        .into_response()
}

/// An episode's thumbnail: the first listed camera's frame at the middle control step.
async fn thumb(State(st): St, UrlPath(id): UrlPath<String>) -> Result<Response, PageError> {
    blocking(&st, move |st| {
        let rec = st.with_catalog(|cat| Ok(cat.get(&id)?))?;
        let no_frames = || PageError::not_found(format!("episode {id} has no camera frames"));
        let camera = rec.meta.cameras.first().ok_or_else(no_frames)?;
        let middle = (rec.meta.length / 2) as usize;
        let jpeg_bytes = st.thumbnail(&rec.meta.file, &camera.name, middle)?;
        Ok(jpeg(Option::clone(&jpeg_bytes).ok_or_else(no_frames)?))
    })
    .await
}

async fn frame(
    State(st): St,
    UrlPath((id, camera, step)): UrlPath<(String, String, usize)>,
) -> Result<Response, PageError> {
    blocking(&st, move |st| {
        let rec = st.with_catalog(|cat| Ok(cat.get(&id)?))?;
        let t = st.timeline(&rec.meta.file)?;
        let cam = t.camera(&camera).ok_or_else(|| {
            PageError::not_found(format!("episode {id} has no camera {camera:?}"))
        })?;
        if step >= t.steps().max(1) {
            return Err(PageError::not_found(format!(
                "episode {id} has {} steps; there is no step {step}",
                t.steps()
            )));
        }
        let k = t.frame_at(cam, step).ok_or_else(|| {
            PageError::not_found(format!("camera {camera:?} of episode {id} has no frames"))
        })?;
        Ok(jpeg(t.cameras[cam].jpegs[k].clone()))
    })
    .await
}

#[derive(Deserialize)]
struct LabelForm {
    token: Option<String>,
    success: String,
    curator: String,
}

#[derive(Deserialize)]
struct TagForm {
    token: Option<String>,
    #[serde(default)]
    add: String,
    #[serde(default)]
    remove: String,
    curator: String,
}

#[derive(Deserialize)]
struct DiscardForm {
    token: Option<String>,
    discard: String,
    curator: String,
}

/// Applies `changes` in order (each its own transaction with its log line) and sends the
/// browser back to the episode.
async fn curate(
    st: Arc<AppState>,
    id: String,
    changes: Vec<Change>,
    curator: String,
) -> Result<Response, PageError> {
    blocking(&st, move |st| {
        let full = st.with_catalog(|cat| {
            let mut full = cat.resolve_id(&id)?;
            for c in &changes {
                full = cat.curate(&full, c, curator.trim())?;
            }
            Ok(full)
        })?;
        Ok(Redirect::to(&format!("/episodes/{full}")).into_response())
    })
    .await
}

async fn relabel(
    State(st): St,
    UrlPath(id): UrlPath<String>,
    headers: HeaderMap,
    Form(f): Form<LabelForm>,
) -> Result<Response, PageError> {
    st.access.check_write(&headers, f.token.as_deref())?;
    let value = match f.success.as_str() {
        "true" => Some(true),
        "false" => Some(false),
        "unknown" => None,
        other => {
            return Err(PageError::bad_request(format!(
                "success must be true, false or unknown, not {other:?}"
            )))
        }
    };
    curate(st, id, vec![Change::Label(value)], f.curator).await
}

async fn retag(
    State(st): St,
    UrlPath(id): UrlPath<String>,
    headers: HeaderMap,
    Form(f): Form<TagForm>,
) -> Result<Response, PageError> {
    st.access.check_write(&headers, f.token.as_deref())?;
    let mut changes = Vec::new();
    for t in f.add.split([',', ' ']).filter(|t| !t.is_empty()) {
        changes.push(Change::AddTag(t.to_string()));
    }
    for t in f.remove.split([',', ' ']).filter(|t| !t.is_empty()) {
        changes.push(Change::RemoveTag(t.to_string()));
    }
    if changes.is_empty() {
        return Err(PageError::bad_request("name a tag to add or to remove"));
    }
    curate(st, id, changes, f.curator).await
}

async fn discard(
    State(st): St,
    UrlPath(id): UrlPath<String>,
    headers: HeaderMap,
    Form(f): Form<DiscardForm>,
) -> Result<Response, PageError> {
    st.access.check_write(&headers, f.token.as_deref())?;
    let change = match f.discard.as_str() {
        "true" => Change::Discard,
        "false" => Change::Restore,
        other => {
            return Err(PageError::bad_request(format!(
                "discard must be true or false, not {other:?}"
            )))
        }
    };
    curate(st, id, vec![change], f.curator).await
}

async fn subsets_page(State(st): St) -> Result<Markup, PageError> {
    catalog_page(&st, |cat| Ok(cat.subsets()?), |l, w| subsets::list(l, w)).await
}

#[derive(Deserialize)]
struct SubsetForm {
    token: Option<String>,
    name: String,
    query: String,
}

async fn create_subset(
    State(st): St,
    headers: HeaderMap,
    Form(f): Form<SubsetForm>,
) -> Result<Response, PageError> {
    st.access.check_write(&headers, f.token.as_deref())?;
    blocking(&st, move |st| {
        let d = st.with_catalog(|cat| Ok(cat.create_subset(f.name.trim(), &f.query)?))?;
        Ok(Redirect::to(&format!("/subsets/{}", url_encode(&d.subset.name))).into_response())
    })
    .await
}

async fn subset_page(State(st): St, UrlPath(name): UrlPath<String>) -> Result<Markup, PageError> {
    catalog_page(&st, move |cat| Ok(cat.subset(&name)?), subsets::detail).await
}

#[derive(Deserialize)]
struct DiffParams {
    a: String,
    b: String,
}

async fn subsets_diff(
    State(st): St,
    UrlQuery(p): UrlQuery<DiffParams>,
) -> Result<Markup, PageError> {
    catalog_page(
        &st,
        move |cat| Ok(cat.diff_subsets(&p.a, &p.b)?),
        subsets::diff,
    )
    .await
}

async fn runs_page(State(st): St) -> Result<Markup, PageError> {
    catalog_page(&st, |cat| Ok(cat.runs()?), |l, w| runs::list(l, w)).await
}

async fn run_page(State(st): St, UrlPath(name): UrlPath<String>) -> Result<Markup, PageError> {
    blocking(&st, move |st| {
        let (run, cps, lineage) = st.with_catalog(|cat| {
            Ok((
                cat.run(&name)?,
                cat.checkpoints(&name)?,
                cat.lineage(&name)?,
            ))
        })?;
        let dir = run_dir(&st.home, &run.name, &cps);
        Ok(runs::detail(
            &run,
            &cps,
            &lineage,
            &dir,
            writing(st).as_ref(),
        ))
    })
    .await
}

/// Where a run's files are: the folder above its checkpoints that holds `metrics.jsonl` (a run
/// may have been written anywhere with `--out`), else HOME/runs/NAME, the learner's default.
fn run_dir(home: &Home, name: &str, cps: &[fowm_catalog::Checkpoint]) -> std::path::PathBuf {
    for c in cps {
        let p = std::path::Path::new(&c.path);
        let p = if p.is_absolute() {
            p.to_path_buf()
        } else {
            home.root().join(p)
        };
        if let Some(dir) = p
            .ancestors()
            .skip(1)
            .take(3)
            .find(|d| d.join("metrics.jsonl").is_file())
        {
            return dir.to_path_buf();
        }
    }
    home.root().join("runs").join(name)
}

async fn lineage_page(
    State(st): St,
    UrlPath(target): UrlPath<String>,
) -> Result<Markup, PageError> {
    let shown = target.clone();
    catalog_page(
        &st,
        move |cat| Ok(cat.lineage(&target)?),
        move |l, w| runs::lineage_page(&shown, l, w),
    )
    .await
}

async fn file(State(st): St, UrlPath(path): UrlPath<String>) -> Result<Response, PageError> {
    blocking(&st, move |st| {
        let full = st.episode_file(&path)?;
        let bytes =
            std::fs::read(&full).map_err(|e| PageError::not_found(format!("{path}: {e}")))?;
        let name = full
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("episode")
            .replace('"', "");
        Response::builder()
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .header(
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"{name}\""),
            )
            .body(Body::from(bytes))
            .map_err(|e| PageError::internal(e.to_string()))
    })
    .await
}

/// A server listening in the background (for tests and embedding): its address, its token, and
/// a handle that stops it when dropped.
pub struct Running {
    /// Where it listens.
    pub addr: SocketAddr,
    /// Its token.
    pub token: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn prepare(
    home: &Home,
    opts: &ServeOptions,
) -> Result<(Arc<AppState>, std::net::TcpListener), WebError> {
    if !opts.bind.ip().is_loopback() && opts.token.is_none() {
        log::info!(
            "{} is not a loopback address: every request will need the token",
            opts.bind
        );
    }
    let access = Access::new(opts.bind, opts.token.clone(), opts.read_only)?;
    let catalog = Catalog::open(home)?;
    let state = Arc::new(AppState::new(
        home.clone(),
        catalog,
        access,
        opts.curator.clone(),
    ));
    let listener = std::net::TcpListener::bind(opts.bind).map_err(|source| WebError::Bind {
        addr: opts.bind,
        source,
    })?;
    listener.set_nonblocking(true).map_err(WebError::Runtime)?;
    Ok((state, listener))
}

/// Starts serving `home`'s catalog on a background thread and returns once it listens.
pub fn start(home: &Home, opts: &ServeOptions) -> Result<Running, WebError> {
    let (state, listener) = prepare(home, opts)?;
    let addr = listener.local_addr().map_err(WebError::Runtime)?;
    let token = state.access.token().to_string();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(WebError::Runtime)?;
    let thread = std::thread::spawn(move || {
        rt.block_on(async move {
            let Ok(l) = tokio::net::TcpListener::from_std(listener) else {
                return;
            };
            let _ = axum::serve(l, router(state))
                .with_graceful_shutdown(async {
                    let _ = rx.await;
                })
                .await;
        });
    });
    Ok(Running {
        addr,
        token,
        stop: Some(tx),
        thread: Some(thread),
    })
}

/// Serves `home`'s catalog until Ctrl-C. `announce` is called once with the address to open
/// (carrying the token when the server is not on loopback) before requests are taken.
pub fn serve(
    home: &Home,
    opts: &ServeOptions,
    announce: impl FnOnce(&str),
) -> Result<(), WebError> {
    let (state, listener) = prepare(home, opts)?;
    let addr = listener.local_addr().map_err(WebError::Runtime)?;
    let url = if state.access.loopback() {
        format!("http://{addr}/")
    } else {
        format!("http://{addr}/?token={}", state.access.token())
    };
    announce(&url);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(WebError::Runtime)?;
    rt.block_on(async move {
        let l = tokio::net::TcpListener::from_std(listener).map_err(WebError::Runtime)?;
        axum::serve(l, router(state))
            .with_graceful_shutdown(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
            .map_err(WebError::Runtime)
    })
}
