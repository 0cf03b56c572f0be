// Fingertip monitor page: one websocket (/ws) pushes {status, delta}; the page keeps one window of samples in
// fixed typed arrays (no growth over hours) and redraws two canvases once per animation frame when data arrived.
"use strict";
(() => {
  const PHASE_COLORS = ["#9e9e9e", "#1e88e5", "#43a047", "#e53935"];
  const CHANNEL_COLORS = ["#111", "#8e24aa", "#00897b", "#f4511e"];
  const $ = (id) => document.getElementById(id);
  // What the page shows, readable by a test or a console user.
  const mon = window.monitor = { updates: 0, seq: null, predCount: null, next: 0, status: null, draws: 0,
                                 traceSum: null, wsOpen: false, lastMessage: null };
  let ring = null;            // {cap, channels, rows, num, force, state}
  let boundaries = [];        // [[sample number, phase], ...]
  let dirty = false;
  let ws = null;

  function makeRing(cap, channels, rows) {
    return { cap, channels, rows, num: new Float64Array(cap).fill(-1),
             force: new Float32Array(cap * Math.max(channels, 1)), state: new Float32Array(cap * Math.max(rows, 1)) };
  }

  function ingest(d) {
    const channels = d.force && d.force.length ? d.force[0].length : (ring ? ring.channels : 0);
    const rows = d.state.length ? d.state[0].length : (ring ? ring.rows : 0);
    if (!ring || ring.cap !== d.window || ring.channels !== channels || ring.rows !== rows) {
      ring = makeRing(d.window, channels, rows);
    }
    for (let k = 0; k < d.seq.length; k++) {
      const n = d.first + k, slot = n % ring.cap;
      ring.num[slot] = n;
      if (d.force) for (let c = 0; c < channels; c++) ring.force[slot * channels + c] = d.force[k][c];
      const s = d.state[k];
      if (s) for (let r = 0; r < rows; r++) ring.state[slot * rows + r] = s[r];
    }
    mon.next = d.next;
    boundaries = d.boundaries;
    if (d.seq.length) dirty = true;
  }

  const fmt = (v, digits) => (v === null || v === undefined) ? "-" : (digits === undefined ? String(v) : v.toFixed(digits));

  function showStatus(s) {
    mon.status = s;
    mon.seq = s.seq;
    mon.predCount = s.pred_count;
    $("seq").textContent = fmt(s.seq);
    $("pred-count").textContent = s.has_readout ? fmt(s.pred_count) : "n/a";
    $("pred-phase").textContent = fmt(s.pred_phase);
    $("phase-source").textContent = s.phase_source ? `(${s.phase_source})` : "";
    $("boundary-source").textContent = s.has_readout ? "readout" : (s.stream === "force samples" ? "segmentation of the window" : "none");
    for (const key of ["frames", "crc_errors", "cobs_errors", "length_errors", "format_errors", "drops", "seq_gaps", "reconnects"]) {
      $(key.replace(/_/g, "-")).textContent = fmt(s[key]);
    }
    $("frames-per-s").textContent = fmt(s.frames_per_s, 0);
    $("staleness").textContent = s.staleness_s === null ? "-" : `${(s.staleness_s * 1000).toFixed(0)} ms`;
    $("device").textContent = s.device ? Object.entries(s.device).map(([k, v]) => `${k} ${v}`).join(", ") : "no device counters on this link";
    const unused = Object.entries(s.unused_frames).filter(([, v]) => v > 0).map(([k, v]) => `${k.replace(/_/g, " ")} ${v}`);
    if (s.ignored_frames) unused.push(`other frame types ${s.ignored_frames}`);
    $("unused").textContent = unused.length ? unused.join(", ") : "none";
    $("last-error").textContent = s.last_error || "";
    const badge = $("link-state");
    badge.textContent = s.link_state;
    badge.className = "badge " + (s.link_state === "receiving" ? "ok" : s.link_state === "stale" ? "warn" : "bad");
    $("source").textContent = s.source;
    $("stream").textContent = `stream of ${s.stream}`;
    $("encoder-note").textContent = s.encoder || "no host encoder";
    $("state-rows").textContent = s.state_width ? `${ring ? ring.rows : 0} of ${s.state_width} shown` : "no state yet";
    const btn = $("record-btn");
    btn.disabled = !s.record_enabled;
    btn.title = s.record_enabled ? "save the force held (up to the record limit) as a recording NPZ"
      : (s.stream === "force samples" ? "start the monitor with --out DIR to record" : "a stream of encoder states has no force to record");
  }

  function drawTrace() {
    const cv = $("trace"), g = cv.getContext("2d"), W = cv.width, H = cv.height;
    const padL = 44, padB = 18, plotW = W - padL - 24, plotH = H - padB - 6;
    g.clearRect(0, 0, W, H);
    g.fillStyle = "#fff"; g.fillRect(0, 0, W, H);
    if (!ring || !ring.channels) {
      $("trace-note").textContent = mon.status && mon.status.stream === "encoder states"
        ? "this stream carries encoder states: there is no force on the wire" : "waiting for samples";
      return;
    }
    $("trace-note").textContent = "";
    const cap = ring.cap, C = ring.channels, n0 = mon.next - cap;
    let lo = Infinity, hi = -Infinity, sum = 0;
    for (let i = 0; i < cap; i++) {
      if (ring.num[i] < n0) continue;
      for (let c = 0; c < C; c++) { const v = ring.force[i * C + c]; lo = Math.min(lo, v); hi = Math.max(hi, v); }
    }
    if (!isFinite(lo)) return;
    if (hi - lo < 0.1) { const m = (hi + lo) / 2; lo = m - 0.05; hi = m + 0.05; }
    const pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
    const x = (n) => padL + plotW * (n - n0) / cap, y = (v) => 6 + plotH * (hi - v) / (hi - lo);
    // grid: 1 s verticals, ~5 force levels
    g.strokeStyle = "#eee"; g.fillStyle = "#666"; g.font = "11px sans-serif"; g.lineWidth = 1;
    const rate = mon.rate || 100;
    for (let s = 0; s <= cap / rate; s++) {
      const xs = padL + plotW * (1 - s * rate / cap);
      g.beginPath(); g.moveTo(xs, 6); g.lineTo(xs, 6 + plotH); g.stroke();
      g.fillText(s ? `-${s} s` : "now", xs - 12, H - 4);
    }
    const step = Math.pow(10, Math.floor(Math.log10((hi - lo) / 4)));
    const tick = [1, 2, 5, 10].map((m) => m * step).find((t) => (hi - lo) / t <= 6);
    for (let v = Math.ceil(lo / tick) * tick; v <= hi; v += tick) {
      g.beginPath(); g.moveTo(padL, y(v)); g.lineTo(padL + plotW, y(v)); g.stroke();
      g.fillText(v.toFixed(tick < 0.1 ? 2 : 1), 2, y(v) + 4);
    }
    // phase boundaries
    g.lineWidth = 2;
    for (const [n, ph] of boundaries) {
      if (n < n0) continue;
      g.strokeStyle = PHASE_COLORS[ph] || "#000";
      g.beginPath(); g.moveTo(x(n), 6); g.lineTo(x(n), 6 + plotH); g.stroke();
    }
    // the trace, oldest to newest
    g.lineWidth = 1.5;
    for (let c = 0; c < C; c++) {
      g.strokeStyle = CHANNEL_COLORS[c % CHANNEL_COLORS.length];
      g.beginPath();
      let pen = false;
      for (let n = n0; n < mon.next; n++) {
        const i = ((n % cap) + cap) % cap;
        if (ring.num[i] !== n) { pen = false; continue; }
        const v = ring.force[i * C + c];
        sum += v;
        if (pen) g.lineTo(x(n), y(v)); else { g.moveTo(x(n), y(v)); pen = true; }
      }
      g.stroke();
    }
    mon.traceSum = sum;
  }

  function drawHeat() {
    const cv = $("heat");
    if (!ring || !ring.rows) return;
    const R = ring.rows, cap = ring.cap, rowPx = Math.max(1, Math.floor(192 / R));
    if (cv.width !== cap || cv.height !== R * rowPx) { cv.width = cap; cv.height = R * rowPx; }
    const g = cv.getContext("2d"), img = g.createImageData(cap, R * rowPx), px = img.data;
    const n0 = mon.next - cap;
    let amax = 1e-6;
    for (let i = 0; i < cap; i++) if (ring.num[i] >= n0) for (let r = 0; r < R; r++) amax = Math.max(amax, Math.abs(ring.state[i * R + r]));
    for (let col = 0; col < cap; col++) {
      const n = n0 + col, i = ((n % cap) + cap) % cap, have = n >= 0 && ring.num[i] === n;
      for (let r = 0; r < R; r++) {
        const v = have ? ring.state[i * R + r] / amax : 0;   // diverging: blue < 0 < red, white at 0
        const red = v > 0 ? 255 : Math.round(255 * (1 + v)), blue = v < 0 ? 255 : Math.round(255 * (1 - v));
        const green = Math.round(255 * (1 - Math.abs(v)));
        for (let k = 0; k < rowPx; k++) {
          const o = 4 * ((r * rowPx + k) * cap + col);
          px[o] = have ? red : 240; px[o + 1] = have ? green : 240; px[o + 2] = have ? blue : 240; px[o + 3] = 255;
        }
      }
    }
    g.putImageData(img, 0, 0);
  }

  function frame() {
    if (dirty) {
      dirty = false;
      drawTrace();
      drawHeat();
      mon.draws++;
    }
    requestAnimationFrame(frame);
  }

  function connect() {
    ws = new WebSocket(`ws://${location.host}/ws`);
    ws.onopen = () => { mon.wsOpen = true; $("ws-state").textContent = "live"; };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      mon.lastMessage = m.type;
      if (m.type === "update") {
        mon.rate = m.delta.rate_hz;
        $("window-s").textContent = String(Math.round(m.delta.window / m.delta.rate_hz));
        ingest(m.delta);
        showStatus(m.status);
        mon.updates++;
      } else if (m.type === "recorded") {
        const lost = m.missing ? `; ${m.missing} tick(s) lost on the link are gaps in t_s` : "";
        $("record-msg").textContent = `saved ${m.path} (${m.samples} samples${lost})`;
      } else if (m.type === "error") {
        $("record-msg").textContent = m.message;
      }
    };
    ws.onclose = () => {
      mon.wsOpen = false;
      $("ws-state").textContent = "monitor server unreachable: retrying every second";
      const badge = $("link-state");
      badge.textContent = "monitor offline"; badge.className = "badge bad";
      setTimeout(connect, 1000);
    };
  }

  $("record-btn").addEventListener("click", () => {
    if (ws && ws.readyState === WebSocket.OPEN) {
      $("record-msg").textContent = "saving...";
      ws.send(JSON.stringify({ cmd: "record" }));
    }
  });
  connect();
  requestAnimationFrame(frame);
})();
