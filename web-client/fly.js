// The Fly page: pick a finished PVN2 job and a layout, type (or draw) an instruction, press
// Fly, and watch the flight decision by decision: the drone's camera, the top-down map with
// the flown path and the predicted visitation and goal distributions, P(stop), and the
// summary at the end. An orchard job flies an episode (a scenario and a seed) instead: the
// camera beside the U-Net's fruit mask, the rule that chose each action, the flown path.
// Talks to /v1/layouts and /v1/flights only.
"use strict";

const POLICY_KINDS = ["pvn2-supervised", "pvn2-sureal"];
const ORCHARD_KINDS = ["orchard-imitation", "orchard-dagger"];
// The orchard path's plot: metres across the canvas, centred on the start.
const ORCHARD_SPAN_M = 8;

// Reads an SSE response body, calling onEvent with each event's parsed data.
async function readEvents(response, onEvent) {
  const reader = response.body.getReader();
  const dec = new TextDecoder();
  let buf = "", data = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buf += dec.decode(value, { stream: true });
    let nl;
    while ((nl = buf.indexOf("\n")) >= 0) {
      const line = buf.slice(0, nl).replace(/\r$/, "");
      buf = buf.slice(nl + 1);
      if (line === "") { if (data) onEvent(JSON.parse(data)); data = ""; }
      else if (line.startsWith("data:")) data += line.slice(5).trim();
    }
  }
}

// Heat colours of the overlays: trajectory orange, goal blue (as in the episode viewer).
const TRAJECTORY = [255, 120, 0], GOAL = [0, 110, 255];

export async function flyPage({ api, el, main, token, onLeave }) {
  const jobs = (await (await api("GET", "/v1/jobs?limit=200")).json()).jobs || [];
  const policies = jobs.filter((j) => (POLICY_KINDS.includes(j.kind) || ORCHARD_KINDS.includes(j.kind)) && j.state === "succeeded");
  const isOrchard = () => ORCHARD_KINDS.includes((policies.find((j) => j.id === jobSelect.value) || {}).kind);
  const jobSelect = el("select", { id: "fly-job" }, policies.map((j) => el("option", { value: j.id }, `${j.id} (${j.kind})`)));
  const world = el("select", { id: "fly-world" }, el("option", { value: "arena-cage" }, "arena-cage"), el("option", { value: "arena-large" }, "arena-large"));
  const seed = el("input", { id: "fly-seed", type: "number", min: 0, value: 0, style: "width: 6em" });
  const text = el("input", { id: "fly-instruction", size: 70, placeholder: "e.g. fly past the barrel on your left and stop at the tree" });
  const speed = el("select", { id: "fly-speed" }, el("option", { value: "real-time" }, "real time"), el("option", { value: "max" }, "as fast as possible"));
  const err = el("div", { class: "error", id: "fly-error" });
  const map = el("canvas", { id: "fly-map", width: 384, height: 384 });
  const camera = el("img", { id: "fly-camera", alt: "the drone's camera" });
  const mask = el("img", { id: "fly-mask", alt: "the U-Net's fruit mask" });
  const scenario = el("select", { id: "fly-scenario" }, ["head-on", "hidden", "no-fruit"].map((s) => el("option", { value: s }, s)));
  const episodeSeed = el("input", { id: "fly-episode-seed", type: "number", min: 0, placeholder: "first evaluation episode", style: "width: 13em" });
  const mapCaption = el("div", { class: "muted" });
  const pstop = el("div", { id: "fly-pstop" }, "P(stop): –");
  const status = el("div", { id: "fly-status", class: "muted" });
  const summary = el("div", { id: "fly-summary" });
  const landmarks = el("div", { id: "fly-landmarks", class: "muted" });
  const logLink = el("span", { id: "fly-log" });
  const flyButton = el("button", { id: "fly-go" }, "Fly");
  const stopButton = el("button", { id: "fly-stop", disabled: "" }, "Stop");
  let layout = null, mapImage = null, start = null, path = [], last = null, flight = null, abort = null;
  // Where the latest orchard flight started (the centre of its plot).
  let orchardStart = null;
  onLeave(() => { if (abort) abort.abort(); });

  // World -> canvas pixels: the map image covers layout.min..layout.max, north up.
  const toPx = (x, y) => {
    const [x0, y0] = layout.min, [x1, y1] = layout.max;
    return [((x - x0) / (x1 - x0)) * map.width, map.height - ((y - y0) / (y1 - y0)) * map.height];
  };
  const toWorld = (px, py) => {
    const [x0, y0] = layout.min, [x1, y1] = layout.max;
    return [x0 + (px / map.width) * (x1 - x0), y0 + ((map.height - py) / map.height) * (y1 - y0)];
  };
  const overlay = (g, v, values, rgb) => {
    const max = values.reduce((a, b) => Math.max(a, b), 0);
    if (!(max > 0)) return;
    const cell = v.side_m / v.cells;
    for (let r = 0; r < v.cells; r++) for (let c = 0; c < v.cells; c++) {
      const p = values[r * v.cells + c];
      if (!(p > 0)) continue;
      const a = Math.sqrt(p / max) * 0.75;
      const wx = v.origin[0] + c * cell, wy = v.origin[1] + r * cell;
      const [px0, py0] = toPx(wx, wy + cell), [px1, py1] = toPx(wx + cell, wy);
      g.fillStyle = `rgba(${rgb[0]},${rgb[1]},${rgb[2]},${a.toFixed(3)})`;
      g.fillRect(px0, py0, px1 - px0 + 0.5, py1 - py0 + 0.5);
    }
  };
  // An orchard flight's path, top down around its start (north up), with the start's heading.
  const drawOrchard = (g) => {
    const s = orchardStart;
    g.fillStyle = "#e8f0e0"; g.fillRect(0, 0, map.width, map.height);
    if (!s) return;
    const k = map.width / ORCHARD_SPAN_M;
    const px = (x, y) => [map.width / 2 + (x - s.x) * k, map.height / 2 - (y - s.y) * k];
    if (path.length) {
      g.strokeStyle = "#cf222e"; g.lineWidth = 2.5; g.beginPath();
      path.forEach(([x, y], i) => { const [u, v] = px(x, y); i ? g.lineTo(u, v) : g.moveTo(u, v); });
      g.stroke();
    }
    const [u, v] = px(s.x, s.y);
    g.fillStyle = "#000"; g.beginPath(); g.arc(u, v, 5, 0, 7); g.fill();
    g.strokeStyle = "#000"; g.lineWidth = 2; g.beginPath(); g.moveTo(u, v);
    g.lineTo(u + 14 * Math.cos(s.yaw), v - 14 * Math.sin(s.yaw)); g.stroke();
  };
  const draw = () => {
    const g = map.getContext("2d");
    g.clearRect(0, 0, map.width, map.height);
    if (isOrchard()) { drawOrchard(g); return; }
    if (!layout) return;
    if (mapImage) g.drawImage(mapImage, 0, 0, map.width, map.height);
    if (last && last.visitation) {
      overlay(g, last.visitation, last.visitation.trajectory, TRAJECTORY);
      overlay(g, last.visitation, last.visitation.goal, GOAL);
      map.setAttribute("data-overlay-step", String(last.index));
    }
    g.font = "11px system-ui"; g.fillStyle = "#fff"; g.strokeStyle = "#000"; g.lineWidth = 3;
    for (const l of layout.landmarks) {
      const [px, py] = toPx(l.position[0], l.position[1]);
      g.strokeText(l.name, px + 4, py - 4); g.fillText(l.name, px + 4, py - 4);
    }
    if (path.length) {
      g.strokeStyle = "#cf222e"; g.lineWidth = 2.5; g.beginPath();
      path.forEach(([x, y], i) => { const [px, py] = toPx(x, y); i ? g.lineTo(px, py) : g.moveTo(px, py); });
      g.stroke();
    }
    if (start) {
      const [px, py] = toPx(start.x, start.y);
      g.fillStyle = "#000"; g.beginPath(); g.arc(px, py, 5, 0, 7); g.fill();
      g.strokeStyle = "#000"; g.lineWidth = 2; g.beginPath(); g.moveTo(px, py);
      g.lineTo(px + 14 * Math.cos(start.yaw), py - 14 * Math.sin(start.yaw)); g.stroke();
    }
  };
  const loadLayout = async () => {
    err.textContent = "";
    const r = await api("GET", `/v1/layouts?world=${world.value}&seed=${Number(seed.value) || 0}`);
    const body = await r.json();
    if (!r.ok) { err.textContent = body.message; return; }
    layout = body; start = { ...layout.start }; path = []; last = null;
    mapImage = new Image();
    mapImage.onload = draw;
    mapImage.src = `data:image/png;base64,${layout.top_down_png}`;
    landmarks.replaceChildren("Landmarks: ", ...layout.landmarks.map((l, i) =>
      el("span", { class: "landmark", title: l.phrases.join(", ") }, i ? ", " : "", l.phrases[0] || l.name)));
    draw();
  };
  // A click on the map moves the start there (facing the same way).
  map.addEventListener("click", (e) => {
    if (!layout || flight || isOrchard()) return;
    const b = map.getBoundingClientRect();
    const [x, y] = toWorld((e.clientX - b.left) * (map.width / b.width), (e.clientY - b.top) * (map.height / b.height));
    start = { x, y, yaw: start ? start.yaw : 0 };
    draw();
  });
  const drawGenerated = () => { if (layout) text.value = layout.generated_instruction; };
  const fly = async () => {
    err.textContent = ""; summary.replaceChildren(); summary.removeAttribute("data-ended"); logLink.replaceChildren(); path = []; last = null;
    const orchard = isOrchard();
    const body = orchard
      ? { job: jobSelect.value, scenario: scenario.value, speed: speed.value, ...(episodeSeed.value !== "" ? { seed: Number(episodeSeed.value) } : {}) }
      : { job: jobSelect.value, world: world.value, layout_seed: Number(seed.value) || 0, instruction: text.value, start, speed: speed.value };
    const r = await api("POST", "/v1/flights", JSON.stringify(body));
    const f = await r.json();
    if (!r.ok) { err.textContent = f.field ? `${f.field}: ${f.message}` : f.message; return; }
    flight = f; flyButton.disabled = true; stopButton.disabled = false;
    orchardStart = orchard ? f.start : null;
    status.textContent = orchard ? `${f.id}: flying ${f.scenario} episode ${f.layout_seed}` : `${f.id}: flying "${f.instruction}"`;
    draw();
    abort = new AbortController();
    try {
      const s = await fetch(`/v1/flights/${f.id}/events`, { headers: { Authorization: `Bearer ${token()}`, Accept: "text/event-stream" }, signal: abort.signal });
      await readEvents(s, (ev) => {
        if (ev.type === "decision") {
          last = ev;
          path.push([ev.pose.position[0], ev.pose.position[1]]);
          camera.src = `data:image/png;base64,${ev.frame_png}`;
          camera.setAttribute("data-index", String(ev.index));
          if (ev.mask_png) mask.src = `data:image/png;base64,${ev.mask_png}`;
          const head = ev.action.mode ? `${ev.action.mode}` : `P(stop): ${ev.action.p_stop.toFixed(2)}`;
          pstop.textContent = `${head} · v ${ev.action.v.toFixed(2)} m/s · ω ${ev.action.w.toFixed(2)} rad/s · decision ${ev.index + 1}`;
          draw();
        } else if (ev.type === "summary") {
          const m = ev.summary;
          summary.replaceChildren(el("b", {}, `${m.ended}`), ` after ${m.decisions} decisions, ${m.path_length_m.toFixed(2)} m flown`,
            m.emd_m !== undefined ? ` · ${m.success ? "success" : "no success"} (EMD ${m.emd_m.toFixed(3)} m)` : "",
            m.fruit_distance_m !== undefined ? ` · ${m.success ? "reached the fruit" : "did not reach the fruit"} (${m.fruit_distance_m.toFixed(2)} m from the pre-grasp pose)` : "",
            m.fruit_seen === false ? " · the fruit never showed" : "",
            ...m.landmarks.map((l) => ` · ${l.name} ${l.distance_m.toFixed(2)} m away`),
            m.unknown_words.length ? ` · unknown words: ${m.unknown_words.join(", ")}` : "");
          summary.setAttribute("data-ended", m.ended);
          logLink.replaceChildren(el("button", { id: "fly-download", onclick: async () => {
            const lr = await api("GET", `/v1/flights/${f.id}/log`);
            const url = URL.createObjectURL(await lr.blob());
            const a = el("a", { href: url, download: `${f.id}.mcap` }); document.body.append(a); a.click(); a.remove();
            setTimeout(() => URL.revokeObjectURL(url), 10000);
          } }, "Download MCAP"));
        } else if (ev.type === "error") {
          err.textContent = ev.message;
        }
      });
    } catch (e) {
      if (!abort.signal.aborted) err.textContent = String(e);
    }
    flight = null; flyButton.disabled = false; stopButton.disabled = true;
  };
  flyButton.addEventListener("click", fly);
  stopButton.addEventListener("click", () => { if (flight) api("DELETE", `/v1/flights/${flight.id}`); });
  world.addEventListener("change", loadLayout);
  seed.addEventListener("change", loadLayout);
  const pvnControls = el("span", {}, " · world ", world, " · layout seed ", seed);
  const orchardControls = el("span", {}, " · scenario ", scenario, " · episode seed ", episodeSeed);
  const instructionRow = el("p", {}, "Instruction ", text, " ", el("button", { id: "fly-generated", onclick: drawGenerated }, "Generated one"));
  // Shows the controls of the chosen job's task.
  const applyTask = () => {
    const orchard = isOrchard();
    for (const [node, on] of [[pvnControls, !orchard], [instructionRow, !orchard], [landmarks, !orchard], [orchardControls, orchard], [mask, orchard]]) {
      node.style.display = on ? "" : "none";
    }
    mapCaption.textContent = orchard
      ? `top down around the start (${ORCHARD_SPAN_M} m across): flown path (red)`
      : "top down (click to set the start): flown path (red), predicted visitation (orange) and goal (blue)";
    path = []; last = null; orchardStart = null; draw();
  };
  jobSelect.addEventListener("change", applyTask);
  main.replaceChildren(el("h2", {}, "Fly"),
    policies.length ? "" : el("p", { class: "error" }, "No finished PVN2 or orchard job yet: train one (the pvn2-toy preset) first."),
    el("p", {}, "Policy ", jobSelect, pvnControls, orchardControls, " · pace ", speed),
    landmarks,
    instructionRow,
    el("p", {}, flyButton, " ", stopButton, " ", logLink), err, status,
    el("div", { class: "viewer" },
      el("div", {}, el("div", { class: "muted" }, "the drone's camera"), camera, mask, pstop),
      el("div", {}, mapCaption, map)),
    summary);
  applyTask();
  await loadLayout();
}
