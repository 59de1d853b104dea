// The operator's screen: one WebSocket from the server (state, events, rings, film), commands by POST.
// No build step, no library: what the browser has.
"use strict";

const $ = (id) => document.getElementById(id);
const ROLE = document.body.dataset.role;
const hmi = { shown: [], lastT: null, ws: null, link: null, film: null, layout: null, status: {}, state: null };
window.hmi = hmi; // for a person at the browser's console (and the browser tests)

function fmt(x, d = 1) { return (typeof x === "number" && isFinite(x)) ? x.toFixed(d) : "–"; }

function setLink(up, why) {
  const el = $("link");
  el.textContent = up ? "connected" : "disconnected" + (why ? " — " + why : "");
  el.className = "link " + (up ? "up" : "down");
  document.body.classList.toggle("down", !up);  // what the page shows is then the last known, dimmed
}

function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  hmi.ws = ws;
  ws.onmessage = (m) => receive(JSON.parse(m.data));
  ws.onclose = () => { setLink(false, "no connection to the screen's server, retrying"); setTimeout(connect, 1000); };
}

function receive(msg) {
  if (msg.link) {
    hmi.link = msg.link;
    if (msg.link.role !== "unknown" && msg.link.role !== ROLE) { location.reload(); return; }
    setLink(msg.link.connected, msg.link.why);
  }
  if (msg.state) showState(msg.state);
  if (msg.events) showEvents(msg.events);
  if (msg.film) showFilm(msg.film);
}

function showState(s) {
  hmi.state = s;
  if (s.t !== hmi.lastT) {
    hmi.lastT = s.t;
    hmi.shown.push(s.t);
    if (hmi.shown.length > 5000) hmi.shown.shift();
  }
  const js = $("job-state");
  js.textContent = s.state;
  js.className = "job-state " + s.state;
  $("state-t").textContent = fmt(s.t, 2);
  $("shown").textContent = hmi.shown.length;
  $("plan").textContent = s.plan || "no plan loaded";
  const prog = s.progress || 0;
  $("progress-bar").style.width = (Math.min(Math.max(prog, 0), 1) * 100) + "%";
  $("progress").textContent = s.progress == null ? "–" : fmt(prog * 100, 1) + " %";
  const dur = hmi.layout ? hmi.layout.duration_s : null;
  $("plan-time").textContent = s.plan_time_s == null ? "–" : fmt(s.plan_time_s, 1) + " s" + (dur ? " of " + fmt(dur, 1) + " s" : "");
  $("where").textContent = s.ring != null ? `ring ${s.ring} pass ${s.pass} · ${s.rings_done} rings done`
    : (s.segment ? `${s.segment} · ${s.rings_done} rings done` : `${s.rings_done || 0} rings done`);
  let sp = `override ${fmt(s.speed_percent, 0)} % · path rate ${fmt(s.rate, 3)}`;
  if (s.speed_limited) sp += ` · held at ${fmt(s.speed_limited.allowed_percent, 0)} % by ${s.speed_limited.joint} (${s.speed_limited.by})`;
  $("speed").textContent = sp;
  const g = s.gun || {};
  $("gun").textContent = g.on ? `ON · ${fmt(g.flux_l_min, 3)} L/min` : "off";
  const fe = s.following_error_max || {};
  $("fe").textContent = `${fmt((fe.value || 0) * 1000, 3)} mm|mrad on ${fe.joint || "–"} (job max ${fmt((fe.job_max || 0) * 1000, 3)})`;
  const c = s.cycle || {};
  $("cycle").textContent = c.cycles != null ? `${c.cycles} cycles · ${c.overruns} overruns · compute ${fmt(c.compute_ms, 3)} ms · late ${fmt(c.lateness_ms, 3)} ms` : "–";
  const faults = s.faults || [];
  $("faults").textContent = faults.length ? faults.map((f) => f.text || JSON.stringify(f)).join("; ") : "none";
  $("faults").className = faults.length ? "bad" : "";
  const it = s.interrupted;
  $("interrupted").hidden = !it;
  if (it) $("interrupted").textContent = `interrupted job: ${it.plan} at ${it.plan_time_s} s, rings done ${it.rings_done}: enable, then resume (or retract)`;
  const slider = $("speed-slider");
  if (slider && document.activeElement !== slider && !slider.dataset.busy) {
    slider.value = s.speed_percent;
    $("speed-value").textContent = fmt(s.speed_percent, 0) + " %";
  }
  if (hmi.layout && !hmi.layout.duct) drawWall();  // the plan-time strip follows the plan time
}

function eventText(e) {
  const rest = Object.entries(e).filter(([k]) => !["kind", "t", "plan_time"].includes(k))
    .map(([k, v]) => `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(", ");
  return `${fmt(e.t, 2).padStart(8)} s  ${e.kind}  ${rest}`;
}

function showEvents(events) {
  const ol = $("events");
  for (const e of events) {
    const li = document.createElement("li");
    li.textContent = eventText(e);
    li.className = e.kind;
    ol.insertBefore(li, ol.firstChild);
  }
  while (ol.children.length > 300) ol.removeChild(ol.lastChild);
}

function showFilm(f) {
  hmi.layout = f.layout;
  hmi.status = f.status || {};
  hmi.film = f.film;
  $("film-note").textContent = f.note || "";
  const ff = f.film;
  if (ff && ff.spots) {
    const sp = ff.spots;
    $("film-figures").textContent = `film so far (1 = design), judged on stations ${ff.band_m[0]}–${ff.band_m[1]} m: ` +
      `mean ${fmt(ff.mean, 3)} · in tolerance ${fmt(ff.in_tolerance * 100, 1)} % · thin ${fmt(ff.thin_share * 100, 1)} % · ` +
      `thick ${fmt(ff.thick_share * 100, 1)} % · thinnest ${fmt(sp.thinnest.film, 3)} at s ${sp.thinnest.s_m} m, θ ${sp.thinnest.theta_deg}° · ` +
      `thickest ${fmt(sp.thickest.film, 3)} at s ${sp.thickest.s_m} m, θ ${sp.thickest.theta_deg}°`;
  } else if (ff) {
    $("film-figures").textContent = "film so far: no finished band to judge yet";
  } else {
    $("film-figures").textContent = f.layout && f.layout.duct ? "film: nothing painted yet" : "–";
  }
  drawWall();
}

const RING_COLOURS = { "painted": "#3c3", "in progress": "#f90", "to do": "#aaa" };

function filmColour(f, tol) {
  const x = Math.max(-1, Math.min(1, (f - 1) / (2 * tol)));
  const lerp = (a, b, t) => Math.round(a + (b - a) * t);
  return x < 0 ? [lerp(100, 40, -x), lerp(200, 90, -x), lerp(100, 255, -x)]
               : [lerp(100, 230, x), lerp(200, 50, x), lerp(100, 50, x)];
}

function b64bytes(s) { const b = atob(s); const a = new Uint8Array(b.length); for (let i = 0; i < b.length; i++) a[i] = b.charCodeAt(i); return a; }

function drawWall() {
  const cv = $("wall"), ctx = cv.getContext("2d"), W = cv.width, H = cv.height;
  ctx.fillStyle = "#333"; ctx.fillRect(0, 0, W, H);
  const lay = hmi.layout;
  ctx.font = "12px sans-serif";
  if (!lay) { ctx.fillStyle = "#ccc"; ctx.fillText("no plan", 10, 20); return; }
  if (!lay.duct) { drawStrip(ctx, W, H, lay); return; }
  const L = lay.duct.length_m, tol = lay.duct.tolerance, span = lay.duct.film_span;
  const M = 14, WW = W - 2 * M;  // a margin: a ring at either end of the duct stays visible
  const X = (s) => M + s / L * WW, Y = (deg) => deg / 360 * H;
  const f = hmi.film;
  if (f && f.image) {
    const { rows, cols } = f.image, film = b64bytes(f.image.film), flags = b64bytes(f.image.flags);
    const img = ctx.createImageData(cols, rows);
    for (let i = 0; i < rows * cols; i++) {
      const v = film[i];
      const rgb = v === 0 ? [51, 51, 51] : filmColour((v - 1) / 254 * span, tol);
      img.data.set([rgb[0], rgb[1], rgb[2], 255], 4 * i);
    }
    const off = document.createElement("canvas"); off.width = cols; off.height = rows;
    off.getContext("2d").putImageData(img, 0, 0);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(off, M, 0, WW, H);
    ctx.strokeStyle = "rgba(255,255,255,0.7)"; ctx.lineWidth = 1;  // thin and thick cells hatched
    const cw = WW / cols, ch = H / rows;
    ctx.beginPath();
    for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) {
      if (flags[r * cols + c]) { ctx.moveTo(M + c * cw, (r + 1) * ch); ctx.lineTo(M + (c + 1) * cw, r * ch); }
    }
    ctx.stroke();
    if (f.band_m) {
      ctx.strokeStyle = "#fff"; ctx.setLineDash([4, 4]);
      for (const s of f.band_m) { ctx.beginPath(); ctx.moveTo(X(s), 0); ctx.lineTo(X(s), H); ctx.stroke(); }
      ctx.setLineDash([]);
    }
  }
  for (const r of lay.rings) {  // the planned rings: painted, in progress, to do
    const st = hmi.status[String(r.ring)] || "to do";
    const width = st === "in progress" ? 4 : 2;
    ctx.beginPath();
    let prev = null;
    for (const [s, deg] of r.pts) {
      if (prev === null || Math.abs(deg - prev) > 180) ctx.moveTo(X(s), Y(deg)); else ctx.lineTo(X(s), Y(deg));
      prev = deg;
    }
    ctx.strokeStyle = "#000"; ctx.lineWidth = width + 3; ctx.stroke();  // dark edge: readable on any film colour
    ctx.strokeStyle = RING_COLOURS[st]; ctx.lineWidth = width; ctx.stroke();
    const label = `${r.ring}${r.pass || ""}`, lx = X(r.pts[0][0]) + 3, ly = 12 + 14 * (r.ring % 2);
    ctx.fillStyle = "rgba(0,0,0,0.7)"; ctx.fillRect(lx - 1, ly - 11, ctx.measureText(label).width + 3, 14);
    ctx.fillStyle = RING_COLOURS[st]; ctx.fillText(label, lx, ly);
  }
  if (f && f.spots) {
    for (const [name, colour, dy] of [["thinnest", "#36f", -14], ["thickest", "#e33", 22]]) {
      const p = f.spots[name];
      ctx.lineWidth = 3;
      ctx.beginPath(); ctx.arc(X(p.s_m), Y(p.theta_deg), 9, 0, 2 * Math.PI);
      ctx.strokeStyle = "#000"; ctx.lineWidth = 5; ctx.stroke();
      ctx.strokeStyle = colour; ctx.lineWidth = 3; ctx.stroke();
      const label = `${name} ${p.film.toFixed(3)}`, x = Math.min(X(p.s_m) + 12, W - 130), y = Math.max(14, Math.min(Y(p.theta_deg) + dy, H - 6));
      ctx.fillStyle = "rgba(0,0,0,0.7)"; ctx.fillRect(x - 2, y - 11, ctx.measureText(label).width + 4, 15);
      ctx.fillStyle = "#fff"; ctx.fillText(label, x, y);
    }
  }
  ctx.fillStyle = "#ccc";
  ctx.fillText(`0 m`, M + 2, H - 4); ctx.fillText(`${L.toFixed(2)} m`, W - M - 45, H - 4);
}

function drawStrip(ctx, W, H, lay) {  // a plan without its duct: the rings along the plan time
  const T = lay.duration_s || 1, X = (t) => t / T * W;
  for (const r of lay.rings) {
    const st = hmi.status[String(r.ring)] || "to do";
    ctx.fillStyle = RING_COLOURS[st];
    ctx.fillRect(X(r.t0), H * 0.3, Math.max(2, X(r.t1) - X(r.t0)), H * 0.4);
    ctx.fillStyle = "#000"; ctx.fillText(`ring ${r.ring}${r.pass || ""}`, X(r.t0) + 4, H * 0.5);
  }
  const s = hmi.state;
  if (s && s.plan_time_s != null) {
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(X(s.plan_time_s), H * 0.2); ctx.lineTo(X(s.plan_time_s), H * 0.8); ctx.stroke();
  }
  ctx.fillStyle = "#ccc";
  ctx.fillText("plan time →  (this plan carries no duct: no unrolled wall)", 10, 16);
}

async function send(verb, body) {
  const reply = $("reply");
  reply.textContent = `${verb} …`; reply.className = "reply";
  try {
    const r = await fetch("/api/cmd/" + verb, { method: "POST", headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body || {}) });
    const j = await r.json();
    reply.textContent = j.ok ? `${verb}: ok (state ${j.state})` : `${verb} refused: ${j.error}` + (j.state ? ` (state ${j.state})` : "");
    reply.className = "reply " + (j.ok ? "ok" : "refused");
  } catch (e) {
    reply.textContent = `${verb}: no answer from the screen's server (${e})`; reply.className = "reply refused";
  }
}

if ($("controls")) {
  for (const b of document.querySelectorAll("#controls button[data-verb]")) b.onclick = () => send(b.dataset.verb);
  const sl = $("speed-slider");
  sl.oninput = () => { $("speed-value").textContent = sl.value + " %"; };
  sl.onchange = async () => { sl.dataset.busy = "1"; await send("speed", { percent: Number(sl.value) }); delete sl.dataset.busy; };
}
drawWall();
connect();
