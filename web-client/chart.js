// A small canvas line chart: one series of (step, value) points with axes and labels.
"use strict";

export function drawChart(canvas, title, points) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || 320, h = canvas.clientHeight || 180;
  canvas.width = w * dpr; canvas.height = h * dpr;
  const g = canvas.getContext("2d");
  g.scale(dpr, dpr);
  g.clearRect(0, 0, w, h);
  g.font = "12px system-ui, sans-serif";
  g.fillStyle = "#222";
  g.fillText(title, 8, 14);
  const pad = { l: 48, r: 10, t: 24, b: 22 };
  const pw = w - pad.l - pad.r, ph = h - pad.t - pad.b;
  g.strokeStyle = "#bbb";
  g.strokeRect(pad.l, pad.t, pw, ph);
  if (!points.length) {
    g.fillStyle = "#888"; g.fillText("no points yet", pad.l + 8, pad.t + 18);
    return;
  }
  const xs = points.map((p) => p.step), ys = points.map((p) => p.value).filter(Number.isFinite);
  let [x0, x1] = [Math.min(...xs), Math.max(...xs)];
  let [y0, y1] = [Math.min(...ys), Math.max(...ys)];
  if (x1 === x0) { x0 -= 1; x1 += 1; }
  // A constant series gets an axis around its value (10% either side, or +-1 around zero) and
  // its value written on the line.
  const constant = y1 === y0;
  if (constant) { const pad = Math.abs(y0) * 0.1 || 1; y0 -= pad; y1 += pad; }
  const X = (x) => pad.l + ((x - x0) / (x1 - x0)) * pw;
  const Y = (y) => pad.t + ph - ((y - y0) / (y1 - y0)) * ph;
  g.fillStyle = "#555";
  g.fillText(fmt(y1), 4, pad.t + 10);
  g.fillText(fmt(y0), 4, pad.t + ph);
  g.fillText(String(x0), pad.l, h - 6);
  const lx = String(x1);
  g.fillText(lx, pad.l + pw - g.measureText(lx).width, h - 6);
  g.strokeStyle = "#1f6feb"; g.lineWidth = 1.5;
  g.beginPath();
  points.forEach((p, i) => (i ? g.lineTo(X(p.step), Y(p.value)) : g.moveTo(X(p.step), Y(p.value))));
  g.stroke();
  g.fillStyle = "#1f6feb";
  if (constant) g.fillText(`constant ${fmt(points[0].value)}`, pad.l + 6, Y(points[0].value) - 6);
  for (const p of points.slice(-1)) { g.beginPath(); g.arc(X(p.step), Y(p.value), 3, 0, 7); g.fill(); }
}

function fmt(v) {
  const a = Math.abs(v);
  if (a === 0) return "0";
  return a >= 1000 || (a > 0 && a < 0.01) ? v.toExponential(2) : v.toFixed(3);
}
