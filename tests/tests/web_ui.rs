//! The web UI in headless Chromium (WebDriver): sign in with the startup URL's token, submit a
//! job from the form (a bad one first, whose error must appear beside its field), watch it
//! reach `succeeded` with points on a metric chart, download a checkpoint, open an episode
//! and scrub it, list the object database with its crops. Screenshots of each page go to
//! `target/web-screenshots/`, and to `docs/images/` when `AVIARY_UPDATE_SCREENSHOTS=1`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Duration;

use aviary_tests::server::Server;
use aviary_tests::webdriver::Browser;
use serde_json::json;

const TOKEN: &str = "web-ui-test-token-42";

fn shot(b: &Browser, name: &str) {
    let png = b.screenshot();
    assert_eq!(&png[1..4], b"PNG", "screenshot is not a PNG");
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("target/web-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(format!("{name}.png")), &png).unwrap();
    if std::env::var("AVIARY_UPDATE_SCREENSHOTS").as_deref() == Ok("1") {
        let docs = root.join("docs/images");
        std::fs::create_dir_all(&docs).unwrap();
        std::fs::write(docs.join(format!("{name}.png")), &png).unwrap();
    }
}

/// Replaces the submit form's JSON and clicks Submit.
fn submit(b: &Browser, spec: &serde_json::Value) {
    b.eval(
        "const t = document.getElementById('spec'); t.value = arguments[0]; t.dispatchEvent(new Event('input'));",
        json!([serde_json::to_string_pretty(spec).unwrap()]),
    );
    b.click("#submit");
}

#[test]
fn the_web_ui_submits_follows_downloads_and_plays_an_episode() {
    let dir = std::env::temp_dir().join(format!("aviary-web-ui-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let server = Server::start(&dir.join("data"), TOKEN, &[]);
    let b = Browser::start(&dir.join("downloads"));
    let base = format!("http://{}", server.addr);

    sign_in(&b, &base);
    the_submit_page_documents_and_checks_a_spec(&b, &base);
    an_orchard_job_succeeds_with_results(&b);
    a_checkpoint_downloads(&b);
    an_episode_scrubs(&b);
    a_pvn2_episode_shows_its_maps(&b, &base);
    the_fly_page_flies_the_trained_policy(&b, &base);
    the_fly_page_flies_an_orchard_episode(&b);
    the_jobs_list_and_object_database_show(&b, &base);
    drop(b);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Signs in through the startup URL; the empty jobs list says so.
fn sign_in(b: &Browser, base: &str) {
    // Sign in through the startup URL; the token leaves the address bar.
    b.goto(&format!("{base}/#token={TOKEN}"));
    b.wait_for(
        "the jobs page",
        Duration::from_secs(20),
        "return document.getElementById('jobs') !== null",
    );
    // The empty jobs list says so and points to Submit.
    let empty = b.wait_for(
        "the empty-state line",
        Duration::from_secs(20),
        "const e = document.getElementById('jobs-empty'); return e && e.textContent",
    );
    assert!(empty.as_str().unwrap().contains("Submit one"), "{empty}");
    let url = b.eval("return location.href", json!([]));
    assert!(
        !url.as_str().unwrap().contains(TOKEN),
        "token left in {url}"
    );
}

/// The submit page: presets, field docs, and a bad spec's error beside its field.
fn the_submit_page_documents_and_checks_a_spec(b: &Browser, base: &str) {
    // The submit page: presets load; a bad spec shows the server's error beside its field.
    b.goto(&format!("{base}/#/submit"));
    b.wait_for(
        "the preset",
        Duration::from_secs(20),
        "const s = document.getElementById('spec'); return s && s.value.includes('\"kind\"')",
    );
    let presets = b.eval(
        "return [...document.querySelectorAll('#preset option')].map(o => o.value)",
        json!([]),
    );
    for k in [
        "smoke",
        "pvn2-toy",
        "orchard-imitation",
        "orchard-dagger",
        "pvn2-supervised",
        "rollout",
    ] {
        assert!(
            presets.as_array().unwrap().iter().any(|p| p == k),
            "{presets}"
        );
    }
    // It opens on the two-minute smoke preset and says what it runs and how long it takes.
    let first = b.eval(
        "return [document.getElementById('preset').value, document.getElementById('preset-about').textContent]",
        json!([]),
    );
    assert_eq!(first[0], "smoke", "{first}");
    assert!(first[1].as_str().unwrap().contains("minutes"), "{first}");
    // The config's fields come with their documentation and defaults, from the schema.
    let docs = b.wait_for(
        "the config field docs",
        Duration::from_secs(20),
        "const r = document.querySelector(\"#config-docs tr[data-field='config.student.steps']\"); return r && r.textContent",
    );
    let docs = docs.as_str().unwrap();
    assert!(
        docs.contains("5000") && docs.contains("Optimizer steps"),
        "{docs}"
    );
    submit(
        b,
        &json!({"kind": "rollout", "rollout": {"world": "orchard", "episodes": 0}}),
    );
    let field = b.wait_for(
        "the field error",
        Duration::from_secs(20),
        "const e = document.querySelector('#field-error .field-error'); return e && e.dataset.field",
    );
    assert_eq!(field, "rollout.episodes");
    b.eval(
        "document.getElementById('config-docs').open = true;",
        json!([]),
    );
    shot(b, "web-submit");
}

/// A small orchard job submitted from the form reaches `succeeded` with its results.
fn an_orchard_job_succeeds_with_results(b: &Browser) {
    // A small real job submitted from the form.
    submit(
        b,
        &json!({
            "kind": "orchard-imitation",
            "job_id": "web-ui-job",
            "seed": 2,
            "config": {
                "teacher": {"episodes": 8, "batch": 8},
                "segmenter": {"steps": 20},
                "student": {"steps": 200, "checkpoint_every": 100},
                "eval": {"head_on": 2, "hidden": 2, "no_fruit": 1, "per_occlusion_bin": 0, "batch": 4}
            }
        }),
    );
    b.wait_for(
        "the job page",
        Duration::from_secs(20),
        "return location.hash === '#/job/web-ui-job'",
    );
    b.wait_for(
        "succeeded",
        Duration::from_secs(900),
        "const s = document.querySelector('#job-state [data-state]'); return s && s.dataset.state === 'succeeded'",
    );
    // Evaluation results are a table; charts are drawn only for series with several points.
    let result = b.wait_for(
        "the results table",
        Duration::from_secs(20),
        "const v = document.querySelector(\"#results tr[data-metric='eval/success_overall'] td.value\"); return v && v.textContent",
    );
    assert!(result.as_str().unwrap().ends_with('%'), "{result}");
    let rows = b.eval(
        "return [...document.querySelectorAll('#results tr')].map(r => r.dataset.metric)",
        json!([]),
    );
    for m in [
        "eval/success_head_on",
        "eval/success_hidden",
        "eval/held_out_cross_entropy_nats",
    ] {
        assert!(
            rows.as_array().unwrap().iter().any(|r| r == m),
            "{m} missing: {rows}"
        );
    }
    let points = b.eval(
        "return [...document.querySelectorAll('canvas.chart')].map(c => Number(c.dataset.points || 0))",
        json!([]),
    );
    assert!(
        points
            .as_array()
            .unwrap()
            .iter()
            .all(|p| p.as_f64().unwrap() >= 2.0),
        "a chart of fewer than two points: {points}"
    );
    let log = b.eval(
        "return document.getElementById('log').textContent",
        json!([]),
    );
    assert!(!log.as_str().unwrap().contains("Some("), "{log}");
    b.wait_for(
        "the episode list",
        Duration::from_secs(20),
        "return document.querySelectorAll('#episodes .episode-link').length",
    );
    shot(b, "web-job");
}

/// The job's checkpoint weights download from their button.
fn a_checkpoint_downloads(b: &Browser) {
    // Download a checkpoint's weights from its button.
    b.click("#checkpoints button.download[data-file='model.safetensors']");
    let downloads = b.downloads.clone();
    let t0 = std::time::Instant::now();
    let file = loop {
        let done: Vec<_> = std::fs::read_dir(&downloads)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
            .collect();
        if let Some(f) = done.first() {
            break f.clone();
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no download");
        std::thread::sleep(Duration::from_millis(200));
    };
    let bytes = std::fs::read(&file).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    assert!(
        header.as_object().unwrap().len() > 5,
        "not a model: {header}"
    );
}

/// An episode of the job opens and scrubs.
fn an_episode_scrubs(b: &Browser) {
    // Open an episode and scrub it.
    b.click("#episodes .episode-link");
    let frames = b.wait_for(
        "the episode's frames",
        Duration::from_secs(60),
        "const s = document.getElementById('scrub'); const i = document.getElementById('frame-img'); return s && i && i.src.startsWith('blob:') && Number(s.max)",
    );
    let mid = (frames.as_f64().unwrap() / 2.0).round() as u64;
    b.eval(
        "const s = document.getElementById('scrub'); s.value = arguments[0]; s.dispatchEvent(new Event('input'));",
        json!([mid]),
    );
    let shown = b.wait_for(
        "the scrubbed frame",
        Duration::from_secs(10),
        "const l = document.getElementById('frame-label'); return l && l.dataset.frame",
    );
    assert_eq!(shown, mid.to_string());
    let drawn = b.wait_for(
        "the frame image",
        Duration::from_secs(10),
        "const i = document.getElementById('frame-img'); return i.complete && i.naturalWidth",
    );
    assert_eq!(drawn, 128, "the frame image did not decode");
    shot(b, "web-episode");
}

/// A PVN2 toy job's episode shows its predicted maps, scrubbed with the frame.
fn a_pvn2_episode_shows_its_maps(b: &Browser, base: &str) {
    // The PVN2 toy preset from the submit page; its episodes show the predicted maps beside
    // the frame and the top-down path, scrubbed together.
    b.goto(&format!("{base}/#/submit"));
    b.wait_for(
        "the presets",
        Duration::from_secs(20),
        "return document.querySelector(\"#preset option[value='pvn2-toy']\") !== null",
    );
    b.eval(
        "const p = document.getElementById('preset'); p.value = 'pvn2-toy'; p.dispatchEvent(new Event('change'));",
        json!([]),
    );
    let spec_text = b.wait_for(
        "the pvn2 spec",
        Duration::from_secs(10),
        "const s = document.getElementById('spec'); return s.value.includes('pvn2-supervised') && s.value",
    );
    let mut spec: serde_json::Value = serde_json::from_str(spec_text.as_str().unwrap()).unwrap();
    spec["job_id"] = "web-ui-pvn2".into();
    submit(b, &spec);
    b.wait_for(
        "the pvn2 job page",
        Duration::from_secs(20),
        "return location.hash === '#/job/web-ui-pvn2'",
    );
    b.wait_for(
        "pvn2 succeeded",
        Duration::from_secs(600),
        "const s = document.querySelector('#job-state [data-state]'); return s && s.dataset.state === 'succeeded'",
    );
    b.wait_for(
        "the pvn2 episode list",
        Duration::from_secs(20),
        "return document.querySelectorAll('#episodes .episode-link').length",
    );
    b.click("#episodes .episode-link");
    let layers = b.wait_for(
        "the map layers",
        Duration::from_secs(60),
        "const c = [...document.querySelectorAll('canvas.layer')]; return c.length === 2 && document.getElementById('frame-img').src.startsWith('blob:') && c.map(x => x.dataset.topic)",
    );
    assert_eq!(layers, json!(["/pvn/visitation", "/pvn/goal"]));
    let last = b.eval(
        "const s = document.getElementById('scrub'); s.value = s.max; s.dispatchEvent(new Event('input')); return [...document.querySelectorAll('canvas.layer')].map(c => Number(c.dataset.step))",
        json!([]),
    );
    let first = b.eval(
        "const s = document.getElementById('scrub'); s.value = 0; s.dispatchEvent(new Event('input')); return [...document.querySelectorAll('canvas.layer')].map(c => Number(c.dataset.step))",
        json!([]),
    );
    assert_eq!(
        first,
        json!([0, 0]),
        "at the first frame the first maps show"
    );
    assert!(
        last.as_array()
            .unwrap()
            .iter()
            .all(|s| s.as_f64().unwrap() > 0.0),
        "scrubbing to the end moves the maps on: {last}"
    );
    b.eval(
        "const s = document.getElementById('scrub'); s.value = Math.round(s.max / 2); s.dispatchEvent(new Event('input'));",
        json!([]),
    );
    shot(b, "web-episode-pvn2");
}

/// The Fly page with the trained `web-ui-pvn2` job: the layout's map and landmarks load, a
/// typed instruction flies in real time, frames and visitation overlays arrive decision by
/// decision (a screenshot mid-flight), and the summary ends it.
fn the_fly_page_flies_the_trained_policy(b: &Browser, base: &str) {
    b.goto(&format!("{base}/#/fly"));
    let names = b.wait_for(
        "the layout",
        Duration::from_secs(30),
        "const j = document.querySelector(\"#fly-job option[value='web-ui-pvn2']\"); const l = document.querySelectorAll('#fly-landmarks .landmark'); return j && l.length && [...l].map(x => x.textContent)",
    );
    assert!(!names.as_array().unwrap().is_empty(), "{names}");
    b.eval(
        "const t = document.getElementById('fly-instruction'); t.value = arguments[0]; t.dispatchEvent(new Event('input'));",
        json!([format!(
            "go towards {} and stop before it",
            names[0].as_str().unwrap_or("the tree")
        )]),
    );
    b.click("#fly-go");
    let step = b.wait_for(
        "frames and overlays",
        Duration::from_secs(60),
        "const c = document.getElementById('fly-camera'); const m = document.getElementById('fly-map'); const i = Number(c.dataset.index); return c.src.startsWith('data:image/png') && m.dataset.overlayStep !== undefined && i >= 3 && i",
    );
    assert!(step.as_f64().unwrap() >= 3.0, "{step}");
    shot(b, "web-fly");
    let ended = b.wait_for(
        "the summary",
        Duration::from_secs(120),
        "const s = document.getElementById('fly-summary'); return s.dataset.ended",
    );
    assert!(
        ["stopped", "timed-out", "crashed"].contains(&ended.as_str().unwrap()),
        "{ended}"
    );
    assert!(
        b.eval(
            "return document.getElementById('fly-download') !== null",
            json!([])
        )
        .as_bool()
        .unwrap(),
        "the log can be downloaded"
    );
}

/// The Fly page with the finished orchard job `web-ui-job` (the page is still open after the
/// PVN2 flight): its scenario controls replace the layout's and the instruction's, and an
/// episode flown at full speed shows the camera, the U-Net's mask and the rule of each
/// decision, then the summary.
fn the_fly_page_flies_an_orchard_episode(b: &Browser) {
    b.eval(
        "const j = document.getElementById('fly-job'); j.value = 'web-ui-job'; j.dispatchEvent(new Event('change')); const s = document.getElementById('fly-speed'); s.value = 'max';",
        json!([]),
    );
    let shown = b.eval(
        "const v = (id) => document.getElementById(id).offsetParent !== null; return [v('fly-scenario'), v('fly-instruction')]",
        json!([]),
    );
    assert_eq!(shown, json!([true, false]), "the orchard controls show");
    b.click("#fly-go");
    let ended = b.wait_for(
        "the orchard summary",
        Duration::from_secs(120),
        "const s = document.getElementById('fly-summary'); return s.dataset.ended",
    );
    assert!(
        ["reached", "timed-out", "crashed", "left-area"].contains(&ended.as_str().unwrap()),
        "{ended}"
    );
    let seen = b.eval(
        "const c = document.getElementById('fly-camera'), m = document.getElementById('fly-mask'); return [c.src.startsWith('data:image/png'), m.src.startsWith('data:image/png'), document.getElementById('fly-pstop').textContent]",
        json!([]),
    );
    assert_eq!(seen[0], true, "{seen}");
    assert_eq!(seen[1], true, "{seen}");
    let line = seen[2].as_str().unwrap();
    assert!(
        ["network", "hold", "search", "hover"]
            .iter()
            .any(|r| line.starts_with(r)),
        "{line}"
    );
    shot(b, "web-fly-orchard");
}

/// The jobs list, then the object database with its crops and a bad upload's error.
fn the_jobs_list_and_object_database_show(b: &Browser, base: &str) {
    b.goto(&format!("{base}/#/jobs"));
    b.wait_for(
        "the job row",
        Duration::from_secs(20),
        "return document.querySelector(\".job-row[data-id='web-ui-job']\") !== null",
    );
    shot(b, "web-jobs");

    // The object database: built-in objects with their crops (rendered on request, fetched
    // with the token); adding one without a name shows the server's error naming it.
    b.goto(&format!("{base}/#/objects"));
    let crops = b.wait_for(
        "the planter's crops",
        Duration::from_secs(60),
        "const imgs = [...document.querySelectorAll(\".object-card[data-name='planter'] img\")]; return imgs.length === 5 && imgs.every(i => i.complete && i.naturalWidth === 32) && imgs.length",
    );
    assert_eq!(crops, 5);
    b.click("#object-add");
    let err = b.wait_for(
        "the refused add",
        Duration::from_secs(20),
        "const e = document.getElementById('object-error'); return e && e.textContent",
    );
    assert!(err.as_str().unwrap().starts_with("name:"), "{err}");
    shot(b, "web-objects");
}
