// glint dashboard: polls the live images and status, follows scene events over SSE.
// Plain JS, no build step; every URL is relative so the page works behind a proxy prefix.
"use strict";

const API = "api/v1";
const LIVE_PERIOD_MS = 500;   // live image refresh
const STATUS_PERIOD_MS = 1000;
const METRICS_PERIOD_MS = 5000;
const PAGE = 24;              // scenes per page
const THUMB_WIDTH = 320;      // px, thumbnail max_width

const $ = (id) => document.getElementById(id);
let offset = 0;

function setBadge(el, text, cls) {
  el.textContent = text;
  el.className = "badge" + (cls ? " " + cls : "");
}

async function json(url, opts) {
  const r = await fetch(url, opts);
  const body = r.status === 204 ? null : await r.json().catch(() => null);
  if (!r.ok) {
    const msg = body && body.error ? body.error.message : r.statusText;
    throw new Error(msg);
  }
  return body;
}

function authHeaders() {
  const t = $("token").value.trim();
  localStorage.setItem("glint-token", t);
  return t ? { Authorization: "Bearer " + t } : {};
}

// Whether the server has a live frame (from the last status poll): until it has one the
// live images are not requested, so a starting or unplugged camera does not fill the
// browser console with 503s.
let hasFrame = false;

// Live view: fetch the next frame only after the previous one is shown (no pile-up). The
// PNG is fetched with `cache: "no-store"` (the server also sends `Cache-Control: no-store`)
// and shown from an object URL, so no cache-busting query is needed: the image routes accept
// only `max_width`.
function pollImage(img, path) {
  let shown = null; // object URL currently on screen
  const load = async () => {
    if (!hasFrame) { setTimeout(load, LIVE_PERIOD_MS); return; }
    try {
      const r = await fetch(`${API}/live/${path}`, { cache: "no-store" });
      if (!r.ok) throw new Error(r.statusText);
      const url = URL.createObjectURL(await r.blob());
      await new Promise((resolve, reject) => {
        img.onload = resolve;
        img.onerror = reject;
        img.src = url;
      });
      if (shown) URL.revokeObjectURL(shown);
      shown = url;
      setTimeout(load, LIVE_PERIOD_MS);
    } catch (e) {
      setTimeout(load, 4 * LIVE_PERIOD_MS);
    }
  };
  load();
}

async function refreshStatus() {
  try {
    const s = await json(`${API}/status`);
    hasFrame = s.camera.has_frame;
    const st = s.camera.state.state + (s.camera.state.attempt ? ` #${s.camera.state.attempt}` : "");
    setBadge($("camera-state"), `camera: ${st}`, st === "streaming" ? "ok" : "bad");
    setBadge($("fps"), `${s.camera.fps.toFixed(1)} fps`);
    setBadge($("dropped"), `${s.camera.dropped_frames_total} dropped`,
      s.camera.dropped_frames_total ? "bad" : "");
    setBadge($("store"), `store: ${s.store.scenes} scenes, ${(s.store.bytes / 1e6).toFixed(1)} MB`);
  } catch (e) {
    hasFrame = false;
    setBadge($("camera-state"), "server unreachable", "bad");
  }
}

function sceneCard(s) {
  const d = document.createElement("div");
  d.className = "scene";
  const img = document.createElement("img");
  img.loading = "lazy";
  img.alt = `scene ${s.id}`;
  img.src = `${API}/scenes/${s.id}/rgb.png?max_width=${THUMB_WIDTH}`;
  const meta = document.createElement("div");
  meta.className = "meta";
  const when = new Date(s.captured_at_unix_ms).toLocaleString();
  meta.textContent = `#${s.id} · ${when}${s.note ? " · " + s.note : ""}${s.has_poses ? " · poses" : ""}`;
  const links = document.createElement("div");
  for (const [label, href] of [["depth", `${API}/scenes/${s.id}/depth.png`], ["BOP", `${API}/scenes/${s.id}/bop`]]) {
    const a = document.createElement("a");
    a.href = href;
    a.textContent = label;
    links.appendChild(a);
  }
  const del = document.createElement("button");
  del.textContent = "delete";
  del.onclick = async () => {
    try {
      await json(`${API}/scenes/${s.id}`, { method: "DELETE", headers: authHeaders() });
    } catch (e) { message(e.message, true); }
  };
  links.appendChild(del);
  d.append(img, meta, links);
  return d;
}

// Scene cards by id, with the summary they show: a refresh keeps unchanged cards, so their
// thumbnails are not fetched again (or cut off mid-load) on every scene event.
const cards = new Map();

function cachedCard(s) {
  const key = JSON.stringify(s);
  const hit = cards.get(s.id);
  if (hit && hit.key === key) return hit.el;
  const el = sceneCard(s);
  cards.set(s.id, { key, el });
  return el;
}

async function refreshScenes() {
  try {
    const p = await json(`${API}/scenes?offset=${offset}&limit=${PAGE}`);
    const shown = p.scenes.map(cachedCard);
    const ids = new Set(p.scenes.map((s) => s.id));
    for (const id of [...cards.keys()]) if (!ids.has(id)) cards.delete(id);
    $("scenes").replaceChildren(...shown);
    $("scene-count").textContent = `${p.total} total`;
    $("prev").disabled = offset === 0;
    $("next").disabled = offset + PAGE >= p.total;
  } catch (e) { message(e.message, true); }
}

async function refreshMetrics() {
  try {
    const r = await fetch("metrics");
    const lines = (await r.text())
      .split("\n").filter((l) => l && !l.startsWith("#") && !l.includes("_bucket"));
    // Camera figures first, then the per-route HTTP counters.
    const camera = lines.filter((l) => l.startsWith("glint_camera_"));
    $("metrics").textContent = [...camera, ...lines.filter((l) => !camera.includes(l))].join("\n");
  } catch (e) { /* status badge already reports an unreachable server */ }
}

function message(text, bad) {
  $("message").textContent = text;
  $("message").className = bad ? "bad" : "";
}

async function capture() {
  const note = $("note").value.trim();
  try {
    const s = await json(`${API}/capture`, {
      method: "POST",
      headers: { "Content-Type": "application/json", ...authHeaders() },
      body: JSON.stringify(note ? { note } : {}),
    });
    message(`captured scene #${s.id}`);
  } catch (e) { message(`capture failed: ${e.message}`, true); }
}

function followEvents() {
  const es = new EventSource(`${API}/events`);
  es.onopen = () => setBadge($("conn"), "events: live", "ok");
  es.onerror = () => setBadge($("conn"), "events: reconnecting", "bad");
  for (const kind of ["scene_created", "scene_deleted", "lagged"]) {
    es.addEventListener(kind, () => refreshScenes());
  }
}

$("token").value = localStorage.getItem("glint-token") || "";
$("capture").onclick = capture;
$("prev").onclick = () => { offset = Math.max(0, offset - PAGE); refreshScenes(); };
$("next").onclick = () => { offset += PAGE; refreshScenes(); };
pollImage($("live-rgb"), "rgb.png");
pollImage($("live-depth"), "depth.png");
refreshStatus(); setInterval(refreshStatus, STATUS_PERIOD_MS);
refreshMetrics(); setInterval(refreshMetrics, METRICS_PERIOD_MS);
refreshScenes();
followEvents();
