//! `fowm serve` in a real browser: Debian's Chromium, headless, driven over WebDriver by
//! chromedriver (both installed by scripts/setup), walking the main path a curator takes: run a
//! query, narrow it by a facet, open an episode and move the time slider (the frame and every
//! plot's cursor follow), relabel it (checked in the catalog with sqlite3), freeze the query as
//! a subset (seen by `fowm catalog subset list`), and open a run's page with its curves.
//! Screenshots of each page go to the folder in FOWM_SCREENSHOTS when it is set (the README's
//! come from `FOWM_SCREENSHOTS=docs/screenshots`).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::key::Key;
use fantoccini::{Client, ClientBuilder, Locator};
use fowm_testkit::sqlite::sqlite3;

use crate::common::{fowm, ok};
use crate::web::{recorded_home, serve};

struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// chromedriver on a free loopback port, once it answers.
fn chromedriver() -> (Driver, u16) {
    let port = free_port();
    let child = Command::new("chromedriver")
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver runs (scripts/setup installs Debian's chromium-driver)");
    let d = Driver(child);
    let started = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "chromedriver did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    (d, port)
}

async fn browser(port: u16) -> Client {
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        serde_json::json!({
            "binary": "/usr/bin/chromium",
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--window-size=1280,1100", "--no-first-run", "--disable-extensions"]
        }),
    );
    ClientBuilder::native()
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await
        .expect("a WebDriver session with headless Chromium")
}

async fn shot(c: &Client, name: &str) {
    if let Some(dir) = std::env::var_os("FOWM_SCREENSHOTS") {
        let dir = PathBuf::from(dir);
        std::fs::create_dir_all(&dir).unwrap();
        let png = c.screenshot().await.unwrap();
        std::fs::write(dir.join(format!("{name}.png")), png).unwrap();
    }
}

async fn text(c: &Client, css: &str) -> String {
    // After a click that navigates, the old page's element can go stale under us: look again
    // until the new page answers.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let got = match c.find(Locator::Css(css)).await {
            Ok(e) => e.text().await,
            Err(e) => Err(e),
        };
        match got {
            Ok(t) => return t,
            Err(e) if Instant::now() > deadline => panic!("{css}: {e}"),
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
}

/// Waits until the browser's address satisfies `ok`, so the next look is at the new page.
async fn wait_for_url(c: &Client, what: &str, ok: impl Fn(&str) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let url = c.current_url().await.unwrap();
        if ok(url.as_str()) {
            return;
        }
        assert!(Instant::now() < deadline, "never reached {what}: at {url}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn js(c: &Client, script: &str) -> serde_json::Value {
    c.execute(script, vec![]).await.unwrap()
}

/// A short pretraining run in `home` with its evaluations, so the runs page has curves.
fn pretrained(home: &Path) {
    let out = fowm(home)
        .args([
            "learn",
            "pretrain",
            "--query",
            "task=reach",
            "--task",
            "reach",
        ])
        .args([
            "--config",
            "cpu-state",
            "--device",
            "cpu",
            "--name",
            "webrun",
            "--out",
        ])
        .arg(home.join("runs/webrun"))
        .args([
            "--set",
            "train.offline_steps=40",
            "--set",
            "optim.batch_size=16",
        ])
        .args([
            "--set",
            "train.eval_every=20",
            "--eval-rig",
            "sim",
            "--eval-episodes",
            "1",
        ])
        .args(["--time-scale", "50", "--size", "64"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // Its buffer load showed progress like every long job, in plain lines off a terminal.
    assert!(
        err.contains("buffer [") && err.contains("4/4 episodes"),
        "{err}"
    );
    assert!(
        !err.contains('\r'),
        "no carriage return off a terminal: {err:?}"
    );
}

#[test]
fn a_curator_walks_the_main_path_in_chromium() {
    let home = recorded_home(4);
    pretrained(home.path());
    let s = serve(home.path(), &[]);
    let base = format!("http://{}", s.addr);
    let (_driver, port) = chromedriver();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let c = browser(port).await;

        // 1. A query.
        c.goto(&format!("{base}/episodes")).await.unwrap();
        let q = c.find(Locator::Css("#q")).await.unwrap();
        q.clear().await.unwrap();
        q.send_keys("task=reach -tag=eval").await.unwrap();
        c.find(Locator::Css("form.query button")).await.unwrap().click().await.unwrap();
        wait_for_url(&c, "the query's results", |u| u.contains("q=task%3Dreach")).await;
        let count = text(&c, "#count").await;
        assert!(count.starts_with("4 episodes match"), "{count}");
        shot(&c, "episodes").await;

        // 2. Narrowed by a facet: the first value under "success".
        let facet = c
            .find(Locator::Css("section.facet[data-key=success] a.facet-value"))
            .await
            .unwrap();
        let value = facet.attr("data-value").await.unwrap().unwrap();
        facet.click().await.unwrap();
        let narrowed_q = format!("success%3D{value}");
        wait_for_url(&c, "the narrowed query", |u| u.contains(&narrowed_q)).await;
        let q_now = c.find(Locator::Css("#q")).await.unwrap().prop("value").await.unwrap().unwrap();
        assert_eq!(q_now, format!("task=reach -tag=eval success={value}"));
        let narrowed = text(&c, "#count").await;
        assert!(narrowed.contains("match"), "{narrowed}");

        // 3. An episode, and the slider.
        c.find(Locator::Css("#episodes a.id")).await.unwrap().click().await.unwrap();
        wait_for_url(&c, "an episode page", |u| !u.contains("/episodes?") && u.contains("/episodes/")).await;
        let id = text(&c, "#episode-id").await;
        let frame = c.find(Locator::Css("img.frame")).await.unwrap();
        let src0 = frame.attr("src").await.unwrap().unwrap();
        let cursor0 = js(&c, "return document.querySelector('.chart line.cursor').getAttribute('x1')").await;
        let slider = c.find(Locator::Css("#step")).await.unwrap();
        slider.click().await.unwrap();
        for _ in 0..6 {
            slider.send_keys(&char::from(Key::Right).to_string()).await.unwrap();
        }
        let step = text(&c, "#step-label").await;
        assert_ne!(step, "0", "the slider moved");
        let src1 = frame.attr("src").await.unwrap().unwrap();
        assert_ne!(src0, src1, "the frame follows the slider");
        assert!(src1.ends_with(&format!("/{step}")), "{src1} shows step {step}");
        let cursor1 = js(&c, "return document.querySelector('.chart line.cursor').getAttribute('x1')").await;
        assert_ne!(cursor0, cursor1, "the plot's cursor follows the slider");
        let cursors = js(&c, "return [...document.querySelectorAll('.chart')].map(c => c.dataset.cursor)").await;
        assert!(cursors.as_array().unwrap().iter().all(|v| v.as_str() == Some(step.as_str())), "{cursors}");
        // The new frame really loads.
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let w = js(&c, "const i = document.querySelector('img.frame'); return i.complete ? i.naturalWidth : 0").await;
            if w.as_u64().unwrap_or(0) > 0 {
                break;
            }
            assert!(Instant::now() < deadline, "frame never loaded");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        shot(&c, "episode").await;

        // 4. Relabel, then check the catalog row and its provenance with sqlite3.
        let was = text(&c, "#success-value").await;
        let to = if was == "failure" { "true" } else { "false" };
        c.find(Locator::Css(&format!("#relabel input[name=success][value={to}]")))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        let who = c.find(Locator::Css("#relabel input[name=curator]")).await.unwrap();
        who.clear().await.unwrap();
        who.send_keys("grace").await.unwrap();
        c.find(Locator::Css("#relabel-submit")).await.unwrap().click().await.unwrap();
        // The form comes back to the same address: wait for the page to show the new label.
        let want = if to == "true" { "success" } else { "failure" };
        let deadline = Instant::now() + Duration::from_secs(20);
        while text(&c, "#success-value").await != want {
            assert!(Instant::now() < deadline, "the page never showed {want}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(text(&c, "#label-provenance").await.starts_with("by grace at "));
        let db = home.path().join("catalog.sqlite");
        let row = sqlite3(
            &db,
            &format!(
                "SELECT e.success, json_extract(m.meta_json, '$.label.by'), json_extract(m.meta_json, '$.label.operator'), \
                 json_extract(m.meta_json, '$.label.at') IS NOT NULL FROM episodes e JOIN episode_meta m ON m.seq = e.seq WHERE e.id = '{id}'"
            ),
        );
        assert_eq!(row, vec![format!("{}|human|grace|1", if to == "true" { 1 } else { 0 })]);
        assert_eq!(
            sqlite3(&db, "SELECT episode_id, action, value, curator FROM curation"),
            vec![format!("{id}|label|{to}|grace")]
        );

        // 5. A subset from the query.
        c.goto(&format!("{base}/episodes?q=task%3Dreach%20-tag%3Deval")).await.unwrap();
        c.find(Locator::Css("#subset-name")).await.unwrap().send_keys("browsed").await.unwrap();
        c.find(Locator::Css("#create-subset")).await.unwrap().click().await.unwrap();
        let deadline = Instant::now() + Duration::from_secs(20);
        while !c.current_url().await.unwrap().path().ends_with("/subsets/browsed") {
            let page = c.source().await.unwrap();
            assert!(Instant::now() < deadline, "no subset page after creating it: {page}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let listed = ok(fowm(home.path()).args(["catalog", "subset", "list"]));
        assert!(listed.contains("browsed"), "{listed}");
        c.goto(&format!("{base}/subsets")).await.unwrap();
        assert!(text(&c, "#subsets").await.contains("browsed"));
        shot(&c, "subsets").await;

        // 6. The run's page and its curves.
        c.goto(&format!("{base}/runs")).await.unwrap();
        c.find(Locator::Css("#runs a")).await.unwrap().click().await.unwrap();
        wait_for_url(&c, "the run's page", |u| u.contains("/runs/")).await;
        let _ = text(&c, "h1").await;
        let lines = js(&c, "return document.querySelectorAll('#loss-curve svg polyline, #loss-curve svg path').length").await;
        assert!(lines.as_u64().unwrap() > 0, "the loss curve is drawn");
        let evals = js(&c, "return document.querySelectorAll('#eval-curve svg').length").await;
        assert_eq!(evals.as_u64(), Some(1), "the evaluation curve is drawn");
        assert!(js(&c, "return document.querySelectorAll('#lineage-graph g.node').length").await.as_u64().unwrap() >= 1);
        shot(&c, "run").await;

        c.close().await.unwrap();
    });
}
