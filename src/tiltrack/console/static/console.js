// The tiltrack console's page: the camera, the plots, the state and the operator's controls,
// over one WebSocket (tiltrack.console.server). Written small, with no library: it works offline.
"use strict";

const WINDOW_S = 20;          // the plots show the last 20 s
const HISTORY_MAX = 4000;     // states kept (10 a second: 400 s)
const FRAME_HEADER_BYTES = 16; // a frame message: float64 rendered [ms since the epoch], float64 t [s], JPEG
const MODE_COLOURS = {
  tracking: "#2a7", fallback: "#e90", coasting: "#69c", lost: "#c33", searching: "#a4c",
};
const SERIES = {
  errors: [["x_e", "#c22"], ["y_e", "#27c"], ["d_e", "#393"]],
  commands: [["v", "#c22"], ["\u03c9", "#27c"], ["\u03c9_t", "#393"]],
};

// What the tests and the benchmark read: frames painted and their latency, plot redraws.
const probe = window.tiltrack = {
  frames: 0, frameT: null, latencies: [], plotDraws: 0, states: 0, replies: [], sent: [],
  talk: { state: "idle", level: 0, energy: 0 },
};

const $ = (id) => document.getElementById(id);
const query = new URLSearchParams(location.search);
// The token is typed into the page, kept in memory only and handed to the WebSocket when the
// console asks for it. It is never in an address: a browser keeps addresses, fragment and
// query alike, in its history and sessions. No cookie either: a cookie reaches every port.
let token = null;
let asked = false;  // this socket was asked for the token
if (/(^|[#&?])token=/.test(location.hash + location.search)) {
  $("sign-in-note").textContent = "the token in this address is not used (the browser keeps "
    + "addresses in its history): type it here, and take it out of the address";
}
const history_ = [];
let ws = null;

function signIn(note) {
  $("sign-in").hidden = false;
  if (note) $("sign-in-note").textContent = note;
  $("token").focus();
}

function tokenTyped() {
  const typed = $("token").value.trim();
  if (!typed) return;
  token = typed;
  $("token").value = "";
  $("sign-in").hidden = true;
  if (ws !== null) { ws.onclose = null; ws.close(); }
  connect();
}

$("sign-in-button").addEventListener("click", tokenTyped);
$("token").addEventListener("keydown", (event) => { if (event.key === "Enter") tokenTyped(); });

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const role = query.get("role") || "operator";
  ws = new WebSocket(`${scheme}://${location.host}/ws?role=${encodeURIComponent(role)}`);
  ws.binaryType = "arraybuffer";
  asked = false;
  ws.onopen = () => { $("link").textContent = "open"; };
  ws.onclose = (event) => {
    $("link").textContent = `closed (${event.code}${event.reason ? ": " + event.reason : ""})`;
    if (event.code === 1008 && asked) {  // no token, or not this console's
      signIn(token === null ? "" : "token refused");
      token = null;
    }
  };
  ws.onmessage = (event) => {
    if (event.data instanceof ArrayBuffer) { frameArrived(event.data); return; }
    const message = JSON.parse(event.data);
    if (message.type === "auth-required") {
      asked = true;
      if (token !== null) ws.send(JSON.stringify({ type: "auth", token }));
      else signIn("");
    } else if (message.type === "hello" || message.type === "role") {
      $("role").textContent = message.role;
    } else if (message.type === "state") stateArrived(message.state);
    else if (message.type === "talk-answer") answered(message.sdp);
    else reply(message);
  };
}

// --- the camera -------------------------------------------------------------------------
let decoding = false, pending = null;

function frameArrived(buffer) {
  if (decoding) { pending = buffer; return; }  // a slow page skips frames, never queues them
  decoding = true;
  const header = new DataView(buffer, 0, FRAME_HEADER_BYTES);
  const rendered = header.getFloat64(0, true), t = header.getFloat64(8, true);
  const jpeg = new Blob([buffer.slice(FRAME_HEADER_BYTES)], { type: "image/jpeg" });
  createImageBitmap(jpeg).then((image) => {
    const camera = $("camera");
    if (camera.width !== image.width) camera.width = image.width;
    if (camera.height !== image.height) camera.height = image.height;
    camera.getContext("2d").drawImage(image, 0, 0);
    image.close();
    requestAnimationFrame(() => {  // painted in this frame of the page
      probe.frames += 1;
      probe.frameT = t;  // the robot time of the frame painted last [s]
      probe.latencies.push(performance.timeOrigin + performance.now() - rendered);
      if (probe.latencies.length > 10000) probe.latencies.shift();
    });
  }).catch(() => {}).finally(() => {
    decoding = false;
    if (pending !== null) { const next = pending; pending = null; frameArrived(next); }
  });
}

$("camera").addEventListener("click", (event) => {
  const camera = event.currentTarget;
  const u = event.offsetX * camera.width / camera.clientWidth;
  const v = event.offsetY * camera.height / camera.clientHeight;
  send({ type: "aim", u: Math.round(u * 10) / 10, v: Math.round(v * 10) / 10 });
});

// --- the state and the plots ------------------------------------------------------------
let filled = false;

function stateArrived(state) {
  if (state.t === undefined) return;  // the loop has not stepped yet
  probe.states += 1;
  const last = history_[history_.length - 1];
  if (last !== undefined && state.t < last.t) history_.length = 0;  // a new run
  if (last === undefined || state.t !== last.t) history_.push(state);
  if (history_.length > HISTORY_MAX) history_.shift();
  $("mode").textContent = state.mode + (state.stopped ? " (STOPPED)" : state.paused ? " (paused)" : "");
  const fmt = (value, digits) => value === null ? "-" : value.toFixed(digits);
  const rows = [
    ["t [s]", fmt(state.t, 2)],
    ["mode", state.mode],
    ["SI [px]", `${fmt(state.si, 1)} (switch below ${fmt(state.si_threshold, 1)})`],
    ["target velocity [m/s]", state.velocity.map((v) => fmt(v, 3)).join(", ")],
    ["command v, \u03c9, \u03c9_t", state.command.map((v) => fmt(v, 3)).join(", ")],
    ["features x, y, d_x [px]", state.features.map((v) => fmt(v, 1)).join(", ")],
    ["emergency stop", state.stopped ? "latched" : "off"],
    ["tracking", state.paused ? "paused" : "on"],
  ];
  const list = $("state");
  list.replaceChildren(...rows.flatMap(([name, value]) => {
    const dt = document.createElement("dt"), dd = document.createElement("dd");
    dt.textContent = name; dd.textContent = value;
    return [dt, dd];
  }));
  if (!filled) {  // the forms start from what the controller has
    state.desired.forEach((v, i) => { $(`desired-${i}`).value = v; });
    state.rho.forEach((v, i) => { $(`rho-${i}`).value = v; });
    state.beta.forEach((v, i) => { $(`beta-${i}`).value = v; });
    filled = true;
  }
  drawPlots();
}

function visible() {
  if (history_.length === 0) return [];
  const end = history_[history_.length - 1].t;
  return history_.filter((s) => s.t >= end - WINDOW_S);
}

function drawLines(canvas, states, series, value, extra) {
  const ctx = canvas.getContext("2d"), w = canvas.width, h = canvas.height, left = 44;
  ctx.clearRect(0, 0, w, h);
  if (states.length < 2) return;
  const t0 = states[0].t, t1 = Math.max(states[states.length - 1].t, t0 + 1e-9);
  let lo = Infinity, hi = -Infinity;
  for (const s of states) {
    series.forEach((_, i) => { const y = value(s, i); if (y !== null) { lo = Math.min(lo, y); hi = Math.max(hi, y); } });
    for (const y of extra ? extra(s) : []) { lo = Math.min(lo, y); hi = Math.max(hi, y); }
  }
  if (!isFinite(lo)) { lo = -1; hi = 1; }
  if (hi - lo < 1e-9) { lo -= 1; hi += 1; }
  const pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
  const x = (t) => left + (w - left - 4) * (t - t0) / (t1 - t0);
  const y = (v) => h - 14 - (h - 20) * (v - lo) / (hi - lo);
  ctx.font = "10px sans-serif"; ctx.fillStyle = "#555"; ctx.strokeStyle = "#ddd";
  for (const v of [lo + pad, (lo + hi) / 2, hi - pad]) {
    ctx.beginPath(); ctx.moveTo(left, y(v)); ctx.lineTo(w, y(v)); ctx.stroke();
    ctx.fillText(v.toPrecision(3), 2, y(v) + 3);
  }
  ctx.fillText(`t ${t0.toFixed(1)} .. ${t1.toFixed(1)} s`, left, h - 2);
  if (extra) {  // dashed: the switch threshold
    ctx.setLineDash([5, 4]); ctx.strokeStyle = "#888"; ctx.beginPath();
    states.forEach((s, k) => { const v = extra(s)[0]; k ? ctx.lineTo(x(s.t), y(v)) : ctx.moveTo(x(s.t), y(v)); });
    ctx.stroke(); ctx.setLineDash([]);
  }
  series.forEach(([label, colour], i) => {
    ctx.strokeStyle = colour; ctx.beginPath();
    let drawing = false;
    for (const s of states) {
      const v = value(s, i);
      if (v === null) { drawing = false; continue; }
      drawing ? ctx.lineTo(x(s.t), y(v)) : ctx.moveTo(x(s.t), y(v));
      drawing = true;
    }
    ctx.stroke();
    ctx.fillStyle = colour; ctx.fillText(label, w - 40 * (series.length - i), 10);
  });
}

function drawModes(canvas, states) {
  const ctx = canvas.getContext("2d"), w = canvas.width, h = canvas.height, left = 44;
  ctx.clearRect(0, 0, w, h);
  if (states.length < 2) return;
  const t0 = states[0].t, t1 = states[states.length - 1].t;
  const x = (t) => left + (w - left - 4) * (t - t0) / Math.max(t1 - t0, 1e-9);
  for (let k = 0; k + 1 < states.length; k++) {
    ctx.fillStyle = MODE_COLOURS[states[k].mode] || "#999";
    ctx.fillRect(x(states[k].t), 2, Math.max(x(states[k + 1].t) - x(states[k].t), 1), 22);
  }
  ctx.font = "10px sans-serif"; let at = left;
  for (const [mode, colour] of Object.entries(MODE_COLOURS)) {
    ctx.fillStyle = colour; ctx.fillRect(at, 30, 10, 10);
    ctx.fillStyle = "#333"; ctx.fillText(mode, at + 13, 39); at += 18 + ctx.measureText(mode).width;
  }
}

function drawPlots() {
  const states = visible();
  drawLines($("plot-errors"), states, SERIES.errors, (s, i) => s.errors[i]);
  drawLines($("plot-commands"), states, SERIES.commands, (s, i) => s.command[i]);
  drawLines($("plot-si"), states, [["SI", "#333"]], (s) => s.si, (s) => [s.si_threshold]);
  drawModes($("plot-modes"), states);
  probe.plotDraws += 1;
}

// --- the operator's controls ------------------------------------------------------------
function send(message) {
  if (ws !== null && ws.readyState === WebSocket.OPEN) {
    ws.send(JSON.stringify(message));
    probe.sent.push({ type: message.type, at: performance.timeOrigin + performance.now() });
  }
}

function reply(message) {
  probe.replies.push(message);
  const line = $("reply");
  line.textContent = message.type === "done" ? "done" : message.reason || message.type;
  line.className = message.type;
  if (message.type === "refused" && (message.reason || "").startsWith("talk:") && call !== null) {
    hangUp();
    talkState("refused");
  }
}

for (const kind of ["stop", "resume", "pause", "track"]) {
  $(kind).addEventListener("click", () => send({ type: kind }));
}

function numbers(prefix) {
  return [0, 1, 2].map((i) => Number($(`${prefix}-${i}`).value));
}

$("desired-form").addEventListener("submit", (event) => {
  event.preventDefault();
  send({ type: "set", parameters: { desired: numbers("desired") } });
});
$("gains-form").addEventListener("submit", (event) => {
  event.preventDefault();
  send({ type: "set", parameters: { rho: numbers("rho"), beta: numbers("beta") } });
});

// --- talk: two-way audio over WebRTC (tiltrack.console.talk) ---------------------------
let call = null;

function talkState(state) {
  probe.talk.state = state;
  $("talk-state").textContent = state === "idle" ? "" : `talk: ${state}`;
}

async function startTalk() {
  hangUp();
  talkState("starting");
  const microphone = await navigator.mediaDevices.getUserMedia({ audio: true });
  const pc = new RTCPeerConnection();
  call = { pc, microphone };
  microphone.getTracks().forEach((track) => pc.addTrack(track, microphone));
  pc.ontrack = (event) => {
    $("robot-audio").srcObject = event.streams[0] || new MediaStream([event.track]);
  };
  pc.onconnectionstatechange = () => talkState(pc.connectionState);
  await pc.setLocalDescription(await pc.createOffer());
  await new Promise((done) => {  // the robot takes the offer with its candidates
    if (pc.iceGatheringState === "complete") done();
    else pc.addEventListener("icegatheringstatechange", () => {
      if (pc.iceGatheringState === "complete") done();
    });
  });
  send({ type: "talk", sdp: pc.localDescription.sdp });
}

function answered(sdp) {
  if (call !== null) call.pc.setRemoteDescription({ type: "answer", sdp });
}

function hangUp() {
  if (call === null) return;
  call.microphone.getTracks().forEach((track) => track.stop());
  call.pc.close();
  call = null;
  talkState("idle");
}

$("talk").addEventListener("click", () => {
  startTalk().catch((error) => { talkState(`failed (${error})`); });
});
$("hangup").addEventListener("click", () => { hangUp(); send({ type: "hangup" }); });

setInterval(async () => {  // the robot's voice as the page hears it
  if (call === null) return;
  const stats = await call.pc.getStats();
  stats.forEach((s) => {
    if (s.type === "inbound-rtp" && s.kind === "audio") {
      probe.talk.level = s.audioLevel || 0;
      probe.talk.energy = s.totalAudioEnergy || 0;
    }
  });
}, 250);

connect();
