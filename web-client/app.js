// aviary's web UI: jobs, submission, live job pages, the episode viewer and live flights
// (fly.js). Plain ES modules
// served from the aviary binary; it talks only to the server that serves it.
"use strict";

import { drawChart } from "/ui/chart.js";
import { MAP_LAYERS, decodeEpisode } from "/ui/mcap.js";
import { flyPage } from "/ui/fly.js";

const TOKEN_KEY = "aviary-token";
const main = document.getElementById("main");
let pageTimer = null;
let pageAbort = null;

// ---- sign-in: the startup URL carries the token in the fragment (never sent to the server,
// so it never reaches a log); it moves to session storage and leaves the address bar.
function takeTokenFromUrl() {
  const m = location.hash.match(/^#token=([^&]+)/);
  if (m) {
    sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + "#/jobs");
  }
}
const token = () => sessionStorage.getItem(TOKEN_KEY);

async function api(method, path, body) {
  const r = await fetch(path, {
    method,
    headers: { Authorization: `Bearer ${token()}`, ...(body ? { "Content-Type": "application/json" } : {}) },
    body,
  });
  if (r.status === 401) {
    sessionStorage.removeItem(TOKEN_KEY);
    route();
    throw new Error("the token was refused; sign in again");
  }
  return r;
}

const el = (tag, attrs = {}, ...kids) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== undefined && v !== null) e.setAttribute(k, v);
  }
  for (const k of kids.flat()) e.append(k instanceof Node ? k : document.createTextNode(String(k)));
  return e;
};

function age(t) {
  const s = Math.max(0, Date.now() / 1000 - t);
  if (s < 120) return `${s.toFixed(0)} s`;
  if (s < 7200) return `${(s / 60).toFixed(0)} min`;
  if (s < 172800) return `${(s / 3600).toFixed(0)} h`;
  return `${(s / 86400).toFixed(0)} d`;
}
const stateSpan = (s) => el("span", { class: `state state-${s}`, "data-state": s }, s);
const terminal = (s) => ["succeeded", "failed", "cancelled"].includes(s);
// Rates as percentages, other values with a sensible number of digits; null is "not a number".
function formatValue(name, v) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "n/a";
  if (/success|rate/.test(name) && v >= 0 && v <= 1) return `${(100 * v).toFixed(1)}%`;
  const a = Math.abs(v);
  if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(3);
  return Number.isInteger(v) ? String(v) : v.toFixed(a < 1 ? 4 : 3);
}

function leavePage() {
  if (pageTimer) clearInterval(pageTimer);
  pageTimer = null;
  if (pageAbort) pageAbort.abort();
  pageAbort = null;
}

// ---- pages

function signIn() {
  const input = el("input", { id: "token-input", type: "password", size: 50, placeholder: "token" });
  const err = el("div", { class: "error", id: "signin-error" });
  const go = async () => {
    sessionStorage.setItem(TOKEN_KEY, input.value.trim());
    const r = await fetch("/v1/jobs?limit=1", { headers: { Authorization: `Bearer ${input.value.trim()}` } });
    if (r.ok) { location.hash = "#/jobs"; route(); }
    else { sessionStorage.removeItem(TOKEN_KEY); err.textContent = "That token was refused."; }
  };
  main.replaceChildren(el("h2", {}, "Sign in"),
    el("p", {}, "Open the URL ", el("code", {}, "aviary serve"), " printed at startup, or paste its token (also in ",
      el("code", {}, "<data-dir>/token"), ")."),
    input, " ", el("button", { id: "signin", onclick: go }, "Sign in"), err);
}

async function jobsPage() {
  const filter = el("select", { id: "state-filter" },
    ["", "queued", "running", "succeeded", "failed", "cancelled"].map((s) => el("option", { value: s }, s || "all states")));
  const body = el("tbody");
  const err = el("div", { class: "error" });
  const refresh = async () => {
    try {
      const q = filter.value ? `&state=${filter.value}` : "";
      const list = await (await api("GET", `/v1/jobs?limit=200${q}`)).json();
      if (!list.jobs.length) {
        const none = filter.value ? `No ${filter.value} jobs.` : "No jobs yet.";
        body.replaceChildren(el("tr", { id: "jobs-empty" }, el("td", { colspan: 6 }, `${none} `,
          el("a", { href: "#/submit" }, "Submit one"), " — the smoke preset trains a tiny orchard policy in about two minutes.")));
        err.textContent = "";
        return;
      }
      body.replaceChildren(...list.jobs.map((j) => el("tr", { class: "job-row", "data-id": j.id },
        el("td", {}, el("a", { href: `#/job/${j.id}` }, j.id)),
        el("td", {}, j.kind),
        el("td", {}, stateSpan(j.state)),
        el("td", {}, `${(100 * j.progress).toFixed(0)}%`, el("span", { class: "muted" }, j.stage ? ` ${j.stage}` : "")),
        el("td", {}, age(j.created_at)),
        el("td", {},
          terminal(j.state) ? el("button", { class: "delete", onclick: async () => { await api("DELETE", `/v1/jobs/${j.id}`); refresh(); } }, "Delete")
            : el("button", { class: "cancel", onclick: async () => { await api("POST", `/v1/jobs/${j.id}/cancel`); refresh(); } }, "Cancel")))));
      err.textContent = "";
    } catch (e) { err.textContent = String(e); }
  };
  filter.addEventListener("change", refresh);
  main.replaceChildren(el("h2", {}, "Jobs"), el("p", {}, filter), err,
    el("table", { id: "jobs" }, el("thead", {}, el("tr", {}, ["id", "kind", "state", "progress", "age", ""].map((h) => el("th", {}, h)))), body));
  await refresh();
  pageTimer = setInterval(refresh, 2000);
}

// The fields of one kind's job spec, from the OpenAPI document's schema (the same one the
// server validates against): dotted path, type, default, range and documentation.
function specFields(doc, kind) {
  const schemas = doc.components.schemas;
  const deref = (s) => {
    while (s && s.$ref) s = schemas[s.$ref.split("/").pop()];
    // Option<T> is `oneOf: [{type: null}, T]` (or a type list with "null").
    if (s && s.oneOf) {
      const some = s.oneOf.filter((x) => x.type !== "null");
      if (some.length === 1) return { ...deref(some[0]), description: s.description || deref(some[0]).description };
    }
    return s || {};
  };
  const typeOf = (s) => {
    if (s.enum) return s.enum.map((v) => JSON.stringify(v)).join(" | ");
    const t = [].concat(s.type || "any").filter((x) => x !== "null").join(" | ");
    if (t === "array" && s.items) return `array of ${typeOf(deref(s.items))}${s.minItems === s.maxItems && s.minItems !== undefined ? ` (${s.minItems})` : ""}`;
    return t;
  };
  const range = (s) => [s.minimum !== undefined ? `≥ ${s.minimum}` : "", s.exclusiveMinimum !== undefined ? `> ${s.exclusiveMinimum}` : "",
    // The bounds of 64-bit integers are just "an integer"; they are not worth a column.
    s.maximum !== undefined && s.maximum < 2 ** 53 ? `≤ ${s.maximum}` : "", s.exclusiveMaximum !== undefined ? `< ${s.exclusiveMaximum}` : "", s.pattern ? `matches ${s.pattern}` : ""].filter(Boolean).join(", ");
  const rows = [];
  const walk = (schema, prefix, description) => {
    const s = deref(schema);
    const props = s.properties || {};
    if (s.type === "object" && Object.keys(props).length) {
      for (const [k, v] of Object.entries(props)) {
        if (!prefix && k === "kind") continue;
        walk(v, prefix ? `${prefix}.${k}` : k, v.description);
      }
    } else if (prefix) {
      rows.push({ path: prefix, type: typeOf(s), default: s.default, range: range(s), doc: description || s.description || "" });
    }
  };
  const ref = doc.components.schemas.JobSpec?.discriminator?.mapping?.[kind];
  if (ref) walk({ $ref: ref }, "", "");
  return rows;
}

async function submitPage() {
  const [presets, doc] = await Promise.all([(await fetch("/ui/presets.json")).json(), (await fetch("/openapi.json")).json()]);
  const select = el("select", { id: "preset" }, presets.map((p) => el("option", { value: p.name }, p.name)));
  const about = el("p", { id: "preset-about" });
  const text = el("textarea", { id: "spec", spellcheck: "false" });
  const err = el("div", { id: "field-error" });
  const fields = el("details", { id: "config-docs" });
  let shownKind = null;
  const showFields = () => {
    let kind = null;
    try { kind = JSON.parse(text.value).kind; } catch (_) { return; }
    if (kind === shownKind) return;
    shownKind = kind;
    const rows = specFields(doc, kind);
    fields.replaceChildren(el("summary", {}, rows.length ? `Fields of ${kind} jobs (${rows.length}, all optional)` : `Unknown kind ${JSON.stringify(kind)}`),
      el("table", { class: "fields" }, el("thead", {}, el("tr", {}, ["field", "type", "default", "range", ""].map((h) => el("th", {}, h)))),
        el("tbody", {}, rows.map((r) => el("tr", { "data-field": r.path },
          el("td", {}, el("code", {}, r.path)), el("td", {}, r.type),
          el("td", {}, r.default === undefined ? "" : el("code", {}, JSON.stringify(r.default))),
          el("td", { class: "muted" }, r.range), el("td", {}, r.doc))))));
  };
  const load = () => {
    const p = presets.find((x) => x.name === select.value) || presets[0];
    text.value = JSON.stringify(p.spec, null, 2);
    about.replaceChildren(el("b", {}, `${p.name}: `), p.runs, " ", el("span", { class: "muted" }, `(${p.duration})`));
    err.replaceChildren();
    showFields();
  };
  select.addEventListener("change", load);
  text.addEventListener("input", showFields);
  load();
  const submit = async () => {
    err.replaceChildren();
    const r = await api("POST", "/v1/jobs", text.value);
    const body = await r.json().catch(() => ({}));
    if (r.ok) { location.hash = `#/job/${body.id}`; return; }
    // Show the server's message beside the field it names, and select that field's key.
    const field = body.field || "";
    err.replaceChildren(el("div", { class: "field-error", "data-field": field },
      el("b", {}, field ? `${field}: ` : `HTTP ${r.status}: `), body.message || r.statusText));
    const key = field.split(".").pop();
    const at = key ? text.value.indexOf(`"${key}"`) : -1;
    if (at >= 0) { text.focus(); text.setSelectionRange(at, at + key.length + 2); }
  };
  main.replaceChildren(el("h2", {}, "Submit a job"),
    el("p", {}, "Preset ", select, " (from ", el("code", {}, "examples/jobs/"), "); edit the JSON, then submit."),
    about, text, err, el("p", {}, el("button", { id: "submit", onclick: submit }, "Submit")), fields);
}

// Server-Sent Events over fetch (EventSource cannot send the Authorization header),
// reconnecting with Last-Event-ID until the stream ends at the job's terminal state.
async function followEvents(id, onEvent, signal) {
  let last = 0, ended = false;
  while (!ended && !signal.aborted) {
    try {
      const r = await fetch(`/v1/jobs/${id}/events`, {
        headers: { Authorization: `Bearer ${token()}`, Accept: "text/event-stream", ...(last ? { "Last-Event-ID": String(last) } : {}) },
        signal,
      });
      if (!r.ok) return;
      const reader = r.body.getReader();
      const dec = new TextDecoder();
      let buf = "", evId = null, data = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) { ended = true; break; }
        buf += dec.decode(value, { stream: true });
        let nl;
        while ((nl = buf.indexOf("\n")) >= 0) {
          const line = buf.slice(0, nl).replace(/\r$/, "");
          buf = buf.slice(nl + 1);
          if (line === "") {
            if (data) { if (evId) last = evId; onEvent(JSON.parse(data)); }
            evId = null; data = "";
          } else if (line.startsWith("id:")) evId = Number(line.slice(3).trim());
          else if (line.startsWith("data:")) data += line.slice(5).trim();
        }
      }
    } catch (e) {
      if (signal.aborted) return;
      await new Promise((res) => setTimeout(res, 1000));
    }
  }
}

async function download(path, name) {
  const r = await api("GET", path);
  const url = URL.createObjectURL(await r.blob());
  const a = el("a", { href: url, download: name });
  document.body.append(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
}

async function jobPage(id) {
  const head = el("div");
  const history = el("ul", { id: "state-history" });
  const charts = el("div", { class: "grid", id: "charts" });
  const results = el("tbody", { id: "results" });
  const chartNote = el("p", { class: "muted", id: "charts-empty" }, "No metric has several points yet.");
  const log = el("pre", { class: "log", id: "log" });
  const cks = el("tbody", { id: "checkpoints" });
  const eps = el("ul", { id: "episodes" });
  const series = new Map();
  main.replaceChildren(head,
    el("section", {}, el("h3", {}, "Results"), el("table", { id: "results-table" },
      el("thead", {}, el("tr", {}, ["metric", "value", "at step", "points"].map((h) => el("th", {}, h)))), results)),
    el("section", {}, el("h3", {}, "Metrics"), chartNote, charts),
    el("section", {}, el("h3", {}, "State history"), history),
    el("section", {}, el("h3", {}, "Log"), log),
    el("section", {}, el("h3", {}, "Checkpoints"), el("table", {}, el("thead", {}, el("tr", {}, ["name", "step", "size", "sha256", ""].map((h) => el("th", {}, h)))), cks)),
    el("section", {}, el("h3", {}, "Episodes"), eps));

  const showJob = async () => {
    const r = await api("GET", `/v1/jobs/${id}`);
    if (!r.ok) { head.replaceChildren(el("h2", {}, `No job ${id}`)); return null; }
    const j = await r.json();
    head.replaceChildren(el("h2", {}, `${j.kind} `, el("code", {}, j.id)),
      el("p", {}, "State ", el("span", { id: "job-state" }, stateSpan(j.state)), ` · progress ${(100 * j.progress).toFixed(0)}% ${j.stage || ""} · created ${age(j.created_at)} ago`,
        j.error ? el("div", { class: "error" }, j.error) : ""));
    return j;
  };
  const showFiles = async () => {
    const list = await (await api("GET", `/v1/jobs/${id}/checkpoints`)).json();
    cks.replaceChildren(...list.map((c) => el("tr", {},
      el("td", {}, c.name), el("td", {}, c.step), el("td", {}, `${(c.size / 1024).toFixed(0)} KiB`),
      el("td", { class: "muted" }, c.sha256.slice(0, 12)),
      el("td", {}, ...c.files.map((f) => el("button", { class: "download", "data-file": f, onclick: () => download(`/v1/jobs/${id}/checkpoints/${c.name}?file=${f}`, `${c.name}-${f}`) }, f))))));
    const e = await (await api("GET", `/v1/jobs/${id}/episodes`)).json();
    eps.replaceChildren(...e.episodes.map((x) => el("li", {},
      el("a", { href: `#/job/${id}/episode/${x.n}`, class: "episode-link" }, `episode ${x.n}`),
      ` (${x.file}, ${(x.bytes / 1024).toFixed(0)} KiB) `,
      el("button", { onclick: () => download(`/v1/jobs/${id}/episodes/${x.n}`, `${id}-${x.file}`) }, "download .mcap"))));
  };
  // Every metric's latest value is a row of the results table (evaluation results are single
  // points); a chart is drawn only for series with several points.
  const redraw = (name) => {
    const s = series.get(name);
    const last = s.points[s.points.length - 1];
    const row = el("tr", { "data-metric": name }, el("td", {}, name), el("td", { class: "value" }, formatValue(name, last.value)),
      el("td", {}, last.step), el("td", {}, s.points.length));
    if (s.row) s.row.replaceWith(row); else results.append(row);
    s.row = row;
    if (s.points.length < 2) return;
    if (!s.canvas) {
      s.canvas = el("canvas", { class: "chart", "data-metric": name });
      charts.append(s.canvas);
      chartNote.remove();
    }
    s.canvas.setAttribute("data-points", String(s.points.length));
    drawChart(s.canvas, name, s.points);
  };
  const logLine = (t, text) => {
    log.textContent += `[${new Date(t * 1000).toISOString().slice(11, 19)}] ${text}\n`;
    const lines = log.textContent.split("\n");
    if (lines.length > 500) log.textContent = lines.slice(-500).join("\n");
    log.scrollTop = log.scrollHeight;
  };
  let dirty = new Set();
  const onEvent = (d) => {
    if (d.type === "metric") {
      if (!series.has(d.name)) series.set(d.name, { canvas: null, row: null, points: [] });
      series.get(d.name).points.push({ step: d.step, value: d.value });
      dirty.add(d.name);
    } else if (d.type === "state") {
      history.append(el("li", {}, stateSpan(d.state), ` at ${new Date(d.time * 1000).toLocaleTimeString()}`, d.error ? ` — ${d.error}` : ""));
      logLine(d.time, `state ${d.state}${d.error ? ": " + d.error : ""}`);
      showJob(); showFiles();
    } else if (d.type === "log") logLine(d.time, d.line);
    else if (d.type === "episode") { logLine(d.time || Date.now() / 1000, `episode ${d.index}: ${d.summary?.outcome}`); showFiles(); }
    else if (d.type === "stage") logLine(d.time || Date.now() / 1000, `stage ${d.stage}`);
  };
  await showJob();
  await showFiles();
  pageAbort = new AbortController();
  // Charts redraw at most a few times a second however fast metrics arrive.
  pageTimer = setInterval(() => { for (const n of dirty) redraw(n); dirty = new Set(); }, 300);
  followEvents(id, onEvent, pageAbort.signal);
}

async function episodePage(id, n) {
  main.replaceChildren(el("p", {}, "Loading episode log…"));
  const r = await api("GET", `/v1/jobs/${id}/episodes/${n}`);
  if (!r.ok) { main.replaceChildren(el("p", { class: "error" }, `No episode ${n} for ${id}`)); return; }
  const ep = decodeEpisode(await r.arrayBuffer());
  const img = el("img", { id: "frame-img", alt: "first-person view" });
  const mask = el("img", { id: "mask-img", alt: "mask" });
  // Grounding episodes: the references' masks over the camera image, at their own steps.
  const gimg = el("img", { id: "grounding-img", alt: "grounded references" });
  const map = el("canvas", { id: "top-down", width: 384, height: 384 });
  // One canvas per map layer the log has (PVN2's predicted distributions), same bounds.
  const layerViews = Object.keys(MAP_LAYERS).filter((k) => ep.layers[k]?.length)
    .map((topic) => ({ topic, frames: ep.layers[topic], canvas: el("canvas", { class: "layer", "data-topic": topic, width: 256, height: 256 }) }));
  const scrub = el("input", { id: "scrub", type: "range", min: 0, max: Math.max(0, ep.images.length - 1), value: 0, style: "width: 520px" });
  const label = el("span", { id: "frame-label" });
  const play = el("button", { id: "play" }, "Play");
  const urls = ep.images.map((f) => URL.createObjectURL(f.blob));
  const murls = ep.masks.map((f) => URL.createObjectURL(f.blob));
  const gurls = ep.grounding.map((f) => URL.createObjectURL(f.blob));
  const s = ep.summary || {};
  const objs = ep.objects;
  const pts = [...ep.path.map((p) => [p.x, p.y]), ...objs.map((o) => [o.centre[0], o.centre[1]])];
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs) - 1, Math.max(...xs) + 1, Math.min(...ys) - 1, Math.max(...ys) + 1];
  // Draws the scene top down on `canvas` at time t: an optional map layer (RGBA cells), the
  // objects, the ground truth and the flown path so far.
  const drawTopDown = (canvas, t, layer) => {
    const scale = Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
    const X = (x) => (x - x0) * scale, Y = (y) => canvas.height - (y - y0) * scale;
    const g = canvas.getContext("2d");
    g.clearRect(0, 0, canvas.width, canvas.height);
    if (layer) {
      const [cx, cy] = layer.cellSize;
      for (let r = 0; r < layer.rows; r++) {
        for (let c = 0; c < layer.cols; c++) {
          const o = r * layer.stride + c * layer.cell, d = layer.data;
          if (!d[o + 3]) continue;
          g.fillStyle = `rgba(${d[o]},${d[o + 1]},${d[o + 2]},${d[o + 3] / 255})`;
          const wx = layer.origin[0] + c * cx, wy = layer.origin[1] + r * cy;
          g.fillRect(X(wx), Y(wy + cy), cx * scale + 0.5, cy * scale + 0.5);
        }
      }
    }
    for (const o of objs) {
      g.fillStyle = o.colour;
      g.beginPath(); g.arc(X(o.centre[0]), Y(o.centre[1]), Math.max(2, (o.size[0] / 2) * scale), 0, 7); g.fill();
    }
    for (const l of ep.lines) {
      g.strokeStyle = l.id === "ground-truth-path" ? "#1a7f37" : "rgba(207,34,46,0.35)"; g.lineWidth = 2;
      g.beginPath(); l.points.forEach((p, i) => (i ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1])))); g.stroke();
    }
    const flown = ep.path.filter((p) => p.t <= t + 1e-9);
    g.strokeStyle = "#cf222e"; g.lineWidth = 2.5;
    g.beginPath(); flown.forEach((p, i) => (i ? g.lineTo(X(p.x), Y(p.y)) : g.moveTo(X(p.x), Y(p.y)))); g.stroke();
    const cur = flown[flown.length - 1];
    if (cur) { g.fillStyle = "#000"; g.beginPath(); g.arc(X(cur.x), Y(cur.y), 4, 0, 7); g.fill(); }
  };
  // The layer frame in effect at time t: the last one at or before it.
  const layerAt = (frames, t) => {
    let best = null;
    for (const f of frames) if (f.t <= t + 1e-9) best = f;
    return best;
  };
  const drawMap = (t) => {
    drawTopDown(map, t, null);
    for (const v of layerViews) {
      const f = layerAt(v.frames, t);
      v.canvas.setAttribute("data-step", f ? String(v.frames.indexOf(f)) : "");
      drawTopDown(v.canvas, t, f);
    }
  };
  const show = (i) => {
    if (!urls.length) { drawMap(Infinity); label.textContent = "no frames in this log"; return; }
    img.src = urls[i]; if (murls[i]) mask.src = murls[i];
    const t = ep.images[i].t;
    const g = layerAt(ep.grounding, t);
    if (g) gimg.src = gurls[ep.grounding.indexOf(g)];
    label.textContent = ` frame ${i + 1}/${urls.length}, t = ${t.toFixed(2)} s`;
    label.setAttribute("data-frame", String(i));
    drawMap(t);
  };
  scrub.addEventListener("input", () => show(Number(scrub.value)));
  let timer = null;
  play.addEventListener("click", () => {
    if (timer) { clearInterval(timer); timer = null; play.textContent = "Play"; return; }
    play.textContent = "Pause";
    timer = setInterval(() => {
      const i = (Number(scrub.value) + 1) % Math.max(1, urls.length);
      scrub.value = i; show(i);
    }, 100);
  });
  const stopPlaying = () => { if (timer) clearInterval(timer); urls.concat(murls, gurls).forEach((u) => URL.revokeObjectURL(u)); };
  window.addEventListener("hashchange", stopPlaying, { once: true });
  main.replaceChildren(
    el("p", {}, el("a", { href: `#/job/${id}` }, `← job ${id}`)),
    el("h2", {}, `Episode ${n}`),
    ep.instruction ? el("p", { id: "instruction" }, el("b", {}, "Instruction: "), ep.instruction) : "",
    el("p", { id: "episode-summary" }, `${s.world || ""} ${s.scenario || ""} · seed ${s.seed ?? "?"} · outcome `, el("b", {}, s.outcome || "?"),
      s.goal_distance_m !== undefined ? ` · goal distance ${Number(s.goal_distance_m).toFixed(2)} m` : "",
      s.sim_time_s !== undefined ? ` · ${Number(s.sim_time_s).toFixed(1)} s` : ""),
    el("div", { class: "viewer" },
      el("div", {}, el("div", { class: "muted" }, "first person"), img),
      el("div", {}, el("div", { class: "muted" }, "mask"), mask),
      gurls.length ? el("div", {}, el("div", { class: "muted" }, "grounded references (/grounding/masks)"), gimg) : "",
      el("div", {}, el("div", { class: "muted" }, "top down: objects, flown path (red)", ep.lines.some((l) => l.id === "ground-truth-path") ? ", ground truth (green)" : ""), map),
      ...layerViews.map((v) => el("div", {}, el("div", { class: "muted" }, `${MAP_LAYERS[v.topic]} (${v.topic})`), v.canvas))),
    el("p", {}, play, " ", scrub, label),
    el("p", { class: "muted" }, `channels: ${ep.channels.map((c) => c.topic).join(", ")}`));
  show(0);
}

// ---- the object database (few-shot grounding): every object with its crops; add one.

// An authorised image: the crops need the bearer token, which an <img src> cannot send.
function authImage(url, attrs) {
  const img = el("img", attrs);
  api("GET", url).then((r) => (r.ok ? r.blob() : null)).then((b) => {
    if (b) { img.src = URL.createObjectURL(b); img.addEventListener("load", () => URL.revokeObjectURL(img.src), { once: true }); }
  }).catch(() => {});
  return img;
}

async function objectsPage() {
  const list = el("div", { id: "objects" });
  const err = el("div", { class: "error", id: "object-error" });
  const ok = el("div", { class: "muted", id: "object-added" });
  const name = el("input", { id: "object-name", placeholder: "name (e.g. red-stump)", size: 28 });
  const phrases = el("textarea", { id: "object-phrases", rows: 5, cols: 40, placeholder: "one phrase per line (at least 5): the red stump" });
  const files = el("input", { id: "object-images", type: "file", accept: "image/png,image/jpeg", multiple: "" });
  const refresh = async () => {
    const objects = await (await api("GET", "/v1/objects")).json();
    list.replaceChildren(...objects.map((o) => el("div", { class: "object-card", "data-name": o.name },
      el("div", {}, el("b", {}, o.name), o.builtin ? el("span", { class: "muted" }, " built in") : " ",
        o.builtin ? "" : el("button", { class: "delete", onclick: async () => { await api("DELETE", `/v1/objects/${o.name}`); refresh(); } }, "Delete")),
      el("div", { class: "crops" }, o.images.map((u) => authImage(u, { width: 48, height: 48, alt: o.name }))),
      el("div", { class: "muted" }, o.phrases.join(" · ")))));
  };
  const add = async () => {
    err.textContent = ""; ok.textContent = "";
    const form = new FormData();
    form.append("name", name.value.trim());
    for (const p of phrases.value.split("\n").map((x) => x.trim()).filter(Boolean)) form.append("phrase", p);
    for (const f of files.files) form.append("image", f, f.name);
    // No Content-Type here: the browser writes the multipart boundary.
    const r = await fetch("/v1/objects", { method: "POST", headers: { Authorization: `Bearer ${token()}` }, body: form });
    const body = await r.json();
    if (r.ok) { ok.textContent = `Added ${body.name}.`; name.value = ""; phrases.value = ""; files.value = ""; refresh(); }
    else err.textContent = body.field ? `${body.field}: ${body.message}` : body.message;
  };
  main.replaceChildren(el("h2", {}, "Objects"),
    el("p", { class: "muted" }, "Objects few-shot grounding can recognise without retraining: a few images and phrases each. ",
      "Render a landmark's crops with ", el("code", {}, "aviary objects render NAME --out DIR"), "."),
    el("fieldset", { id: "object-form" }, el("legend", {}, "Add an object"),
      el("p", {}, name), el("p", {}, phrases), el("p", {}, "Images (at least 5, PNG or JPEG): ", files),
      el("button", { id: "object-add", onclick: add }, "Add"), err, ok),
    list);
  await refresh();
}

// ---- routing

async function route() {
  leavePage();
  takeTokenFromUrl();
  const h = location.hash || "#/jobs";
  if (h === "#/signout") { sessionStorage.removeItem(TOKEN_KEY); location.hash = "#/jobs"; return; }
  if (!token()) return signIn();
  let m;
  try {
    if ((m = h.match(/^#\/job\/([\w-]+)\/episode\/(\d+)$/))) return await episodePage(m[1], Number(m[2]));
    if ((m = h.match(/^#\/job\/([\w-]+)$/))) return await jobPage(m[1]);
    if (h === "#/submit") return await submitPage();
    if (h === "#/objects") return await objectsPage();
    if (h === "#/fly") {
      return await flyPage({ api, el, main, token, onLeave: (f) => { pageAbort = { abort: f }; } });
    }
    return await jobsPage();
  } catch (e) {
    main.append(el("p", { class: "error" }, String(e)));
  }
}

window.addEventListener("hashchange", route);
route();
