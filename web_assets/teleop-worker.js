// followme teleop, the timing half: owns the WebSocket and sends at 50 Hz on its own thread.
//
// The page's main thread handles input and drawing. Inside the viser UI it shares its thread with a
// 3D scene, which on a slow or software-rendered machine can run it at a few frames per second; a
// 50 Hz send timer there would stall, and the watchdog would stop the chair while the operator drives.
// So the page tells this worker what is held, whenever that changes and at least every 20 ms, and the
// worker sends. If the page stops telling it (frozen, closed) for MAIN_TIMEOUT_MS, the worker lets go.
"use strict";

const PERIOD_MS = 20;
const MAIN_TIMEOUT_MS = 400;
let ws = null;
let url = null;
let held = null;
let lastHeard = 0;
let seq = 0;
let wasHeld = false;
let retryMs = 250;

function open() {
  ws = new WebSocket(url);
  ws.onopen = () => { retryMs = 250; postMessage({ type: "socket", open: true }); };
  ws.onclose = () => {
    postMessage({ type: "socket", open: false });
    wasHeld = false;
    setTimeout(open, retryMs);
    retryMs = Math.min(retryMs * 2, 4000);
  };
  ws.onmessage = (event) => {
    const msg = JSON.parse(event.data);
    if (msg.type === "ack" && typeof msg.t === "number") msg.rtt_ms = performance.now() - msg.t;
    postMessage(msg);
  };
}

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) { ws.send(JSON.stringify(obj)); return true; }
  return false;
}

function step() {
  const alive = performance.now() - lastHeard < MAIN_TIMEOUT_MS;
  const cmd = alive ? held : null;
  if (cmd) {
    send({ type: "cmd", seq: ++seq, v: cmd.v, omega: cmd.omega, deadman: true, t: performance.now() });
    wasHeld = true;
  } else if (wasHeld) {
    send({ type: "cmd", seq: ++seq, v: 0, omega: 0, deadman: false, t: performance.now() });
    wasHeld = false;
  }
  postMessage({ type: "sent", cmd: cmd || { v: 0, omega: 0 }, seq });
}

onmessage = (event) => {
  const m = event.data;
  if (m.type === "connect") { url = m.url; open(); }
  else if (m.type === "held") {
    lastHeard = performance.now();
    const changed = JSON.stringify(m.cmd) !== JSON.stringify(held);
    held = m.cmd;
    if (changed) step(); // a press or a release goes out now, not at the next 20 ms slot
  } else if (m.type === "send") send(m.msg);
};

setInterval(step, PERIOD_MS);
