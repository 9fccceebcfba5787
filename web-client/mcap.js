// Reading aviary's MCAP episode logs in the browser: the MCAP record layout (uncompressed
// chunks, which is what aviary writes) and just enough Protobuf to decode the foxglove
// messages the viewer shows. Spec: https://mcap.dev/spec
"use strict";

const MAGIC = [0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a];

class Cursor {
  constructor(view, offset, end) { this.v = view; this.o = offset; this.end = end; }
  u8() { const x = this.v.getUint8(this.o); this.o += 1; return x; }
  u16() { const x = this.v.getUint16(this.o, true); this.o += 2; return x; }
  u32() { const x = this.v.getUint32(this.o, true); this.o += 4; return x; }
  u64() { const x = this.v.getBigUint64(this.o, true); this.o += 8; return Number(x); }
  bytes(n) { const b = new Uint8Array(this.v.buffer, this.v.byteOffset + this.o, n); this.o += n; return b; }
  str() { return new TextDecoder().decode(this.bytes(this.u32())); }
}

// Parses an MCAP file into {channels: Map(id -> {topic, encoding, schema}), messages: [...]}.
// Each message is {topic, channel, logTime (ns), data (Uint8Array)}.
export function readMcap(buffer) {
  const view = new DataView(buffer);
  for (let i = 0; i < 8; i++) {
    if (view.getUint8(i) !== MAGIC[i]) throw new Error("not an MCAP file");
  }
  const schemas = new Map();
  const channels = new Map();
  const messages = [];
  const walk = (c) => {
    while (c.o + 9 <= c.end) {
      const op = c.u8();
      const len = c.u64();
      const start = c.o;
      const body = new Cursor(c.v, start, start + len);
      if (op === 0x03) {
        const id = body.u16(); const name = body.str(); const encoding = body.str();
        schemas.set(id, { name, encoding });
      } else if (op === 0x04) {
        const id = body.u16(); const schemaId = body.u16();
        const topic = body.str(); const encoding = body.str();
        channels.set(id, { id, topic, encoding, schema: schemas.get(schemaId)?.name ?? "" });
      } else if (op === 0x05) {
        const channelId = body.u16(); body.u32(); const logTime = body.u64(); body.u64();
        const data = body.bytes(start + len - body.o);
        const ch = channels.get(channelId);
        messages.push({ topic: ch ? ch.topic : "?", channel: ch, logTime, data });
      } else if (op === 0x06) {
        body.u64(); body.u64(); body.u64(); body.u32();
        const compression = body.str();
        const recordsLen = body.u64();
        if (compression !== "") throw new Error(`compressed chunks (${compression}) are not supported`);
        walk(new Cursor(c.v, body.o, body.o + recordsLen));
      } else if (op === 0x02) {
        return; // footer
      }
      c.o = start + len;
    }
  };
  walk(new Cursor(view, 8, view.byteLength - 8));
  return { channels, messages };
}

// Protobuf wire format -> Map(tag -> [values]); length-delimited values stay bytes.
export function pb(bytes) {
  const v = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const out = new Map();
  let o = 0;
  const varint = () => {
    let x = 0n, s = 0n;
    for (;;) { const b = v.getUint8(o++); x |= BigInt(b & 0x7f) << s; s += 7n; if (!(b & 0x80)) break; }
    return x;
  };
  while (o < bytes.byteLength) {
    const key = Number(varint()); const tag = key >> 3; const wt = key & 7;
    let val;
    if (wt === 0) val = Number(varint());
    else if (wt === 1) { val = v.getFloat64(o, true); o += 8; }
    else if (wt === 2) { const n = Number(varint()); val = bytes.subarray(o, o + n); o += n; }
    else if (wt === 5) { val = v.getUint32(o, true); o += 4; }
    else throw new Error(`protobuf wire type ${wt}`);
    if (!out.has(tag)) out.set(tag, []);
    out.get(tag).push(val);
  }
  return out;
}

const one = (m, tag, dflt) => (m.get(tag) ?? [dflt])[0];
const vec3 = (b) => { if (!b) return [0, 0, 0]; const m = pb(b); return [one(m, 1, 0), one(m, 2, 0), one(m, 3, 0)]; };
const pose = (b) => (b ? vec3(one(pb(b), 1, null)) : [0, 0, 0]);
const colour = (b) => {
  if (!b) return "rgb(150,150,150)";
  const m = pb(b);
  return `rgba(${255 * one(m, 1, 0)},${255 * one(m, 2, 0)},${255 * one(m, 3, 0)},${one(m, 4, 0)})`;
};

// A foxglove.Grid of RGBA UINT8 cells (aviary's map layers): where it lies and its pixels.
function grid(bytes) {
  const g = pb(bytes);
  const p = one(g, 3, null);
  const origin = p ? vec3(one(pb(p), 1, null)) : [0, 0, 0];
  const cs = one(g, 5, null);
  const cm = cs ? pb(cs) : new Map();
  const cols = one(g, 4, 0), stride = one(g, 6, 4 * cols), cell = one(g, 7, 4);
  const data = one(g, 9, new Uint8Array());
  return { origin, cols, rows: cols ? Math.floor(data.length / stride) : 0, cellSize: [one(cm, 1, 0), one(cm, 2, 0)], stride, cell, data };
}

// Map layers of the viewer (topic -> label), drawn over the top-down map.
export const MAP_LAYERS = {
  "/pvn/visitation": "predicted trajectory",
  "/pvn/goal": "predicted goal",
  "/grounding/map": "grounded references on the ground",
};

// The viewer's model of an episode log.
export function decodeEpisode(buffer) {
  const { channels, messages } = readMcap(buffer);
  const images = [], masks = [], grounding = [], path = [], objects = [], lines = [];
  const layers = {};
  let summary = null, instruction = null;
  const text = new TextDecoder();
  for (const m of messages) {
    if (m.topic === "/camera/image" || m.topic === "/camera/mask" || m.topic === "/grounding/masks") {
      const f = pb(m.data);
      const blob = new Blob([one(f, 2, new Uint8Array())], { type: "image/" + text.decode(one(f, 3, new Uint8Array())) });
      const to = m.topic === "/camera/image" ? images : m.topic === "/camera/mask" ? masks : grounding;
      to.push({ t: m.logTime / 1e9, blob });
    } else if (m.topic === "/drone/pose") {
      const p = pose(one(pb(m.data), 3, null));
      path.push({ t: m.logTime / 1e9, x: p[0], y: p[1], z: p[2] });
    } else if (m.topic === "/world") {
      for (const eb of pb(m.data).get(2) ?? []) {
        const e = pb(eb);
        const id = text.decode(one(e, 3, new Uint8Array()));
        for (const [tag, shape] of [[8, "cube"], [9, "sphere"], [10, "cylinder"]]) {
          for (const pr of e.get(tag) ?? []) {
            const p = pb(pr);
            objects.push({ id, shape, centre: pose(one(p, 1, null)), size: vec3(one(p, 2, null)), colour: colour(one(p, shape === "cylinder" ? 5 : 3, null)) });
          }
        }
        for (const lb of e.get(11) ?? []) {
          const l = pb(lb);
          lines.push({ id, points: (l.get(5) ?? []).map(vec3), colour: colour(one(l, 6, null)) });
        }
      }
    } else if (m.topic in MAP_LAYERS) {
      (layers[m.topic] ??= []).push({ t: m.logTime / 1e9, ...grid(m.data) });
    } else if (m.topic === "/summary") {
      summary = JSON.parse(text.decode(m.data));
    } else if (m.topic === "/instruction") {
      instruction = JSON.parse(text.decode(m.data)).text;
    }
  }
  return { channels: [...channels.values()], images, masks, grounding, path, objects, lines, layers, summary, instruction };
}
