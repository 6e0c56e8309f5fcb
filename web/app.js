// glint dashboard: polls the live images and status, follows scene events over SSE, shows a
// scene's poses (overlay, per-object table, stage times; issue 15 item 6), acts out picks on
// the sim camera and charts the operator's numbers. Plain JS, no build step, no libraries
// (the charts are inline SVG); every URL is relative so the page works behind a proxy prefix.
"use strict";

const API = "api/v1";
const LIVE_PERIOD_MS = 500;   // live image refresh
const STATUS_PERIOD_MS = 1000;
const METRICS_PERIOD_MS = 5000;
const PAGE = 24;              // scenes per page
const THUMB_WIDTH = 320;      // px, thumbnail max_width
const PICKS_PAGE = 500;       // picks fetched for the charts (the API's largest page)
const CHART_HOURS = 12;       // hourly bins of the pick charts
const CHART_SCENES = 30;      // reasoning times kept for the chart
const HOUR_MS = 3600e3;
const DEG_PER_RAD = 180 / Math.PI;
const MM_PER_M = 1000;
const SVG_NS = "http://www.w3.org/2000/svg";
const CHART_W = 300, CHART_H = 90, CHART_PAD = 12; // SVG user units
const STAGE_ROW_H = 16, STAGE_LABEL_W = 80, STAGE_VALUE_W = 60; // SVG user units
const BAR_GAP = 2, LABEL_GAP = 4;                  // SVG user units between bars, bar and label
const BASELINE = 0.7;                              // text baseline, fraction of a stage row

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

// Shows the PNG at `url` in `img`: fetched with `cache: "no-store"` (the server also sends
// `Cache-Control: no-store`) and shown from an object URL, so no cache-busting query is
// needed (the image routes accept only `max_width`). Resolves once it is painted.
async function showPng(img, url) {
  const r = await fetch(url, { cache: "no-store" });
  if (!r.ok) throw new Error(r.statusText);
  const obj = URL.createObjectURL(await r.blob());
  await new Promise((resolve, reject) => {
    img.onload = resolve;
    img.onerror = reject;
    img.src = obj;
  });
  if (img.dataset.objectUrl) URL.revokeObjectURL(img.dataset.objectUrl);
  img.dataset.objectUrl = obj;
  img.dataset.source = url; // what is on screen (the browser test reads it)
}

// Live view: fetch the next frame only after the previous one is shown (no pile-up), while
// `ready()` holds.
function pollImage(img, path, ready = () => hasFrame) {
  const load = async () => {
    if (!ready()) { setTimeout(load, LIVE_PERIOD_MS); return; }
    try {
      await showPng(img, `${API}/live/${typeof path === "function" ? path() : path}`);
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
    const r = s.reasoning;
    if (r && r.last_scene_id != null) {
      anyPoses = true;
      if (!reasoningTimes.length) recordReasoning(r.last_scene_id, r.last_seconds);
    }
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
  img.title = s.has_poses ? "show its poses" : "no poses yet";
  img.onclick = () => selectScene(s.id, s.has_poses);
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
    // On load, show the newest posed scene of the page.
    const posed = p.scenes.find((s) => s.has_poses);
    if (selected == null && posed) selectScene(posed.id, true);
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
    selectScene(s.id, false);
  } catch (e) { message(`capture failed: ${e.message}`, true); }
}

// ---- Poses: overlay, table, stage times (issue 15 item 6) ----

let selected = null;     // scene whose poses are shown
let anyPoses = false;    // some scene has poses: the live overlay can be fetched
const liveView = () => $("view-live").checked;
// The instance-mask layer under the contours (issue #17: the masks the scene was reasoned with).
const layerQuery = () => ($("layer-masks").checked ? "?layer=masks" : "");

let posesShown = null;   // scene whose poses are on screen

function selectScene(id, hasPoses) {
  // A capture's reply can come after its poses_ready: keep the poses then.
  if (!hasPoses && posesShown === id) return;
  selected = id;
  $("poses-scene").textContent = hasPoses ? `scene #${id}` : `scene #${id}: reasoning…`;
  if (hasPoses) loadPoses(id);
}

const fixed = (v, digits) => (v == null || !Number.isFinite(v) ? "–" : v.toFixed(digits));
// `not_picked_because` of GET poses: null = the next pick, else the policy's reason.
const verdictText = (v) => (v == null ? "next pick" : v === "outranked" ? "pickable (outranked)" : v.replace(/_/g, " "));

function cell(text) {
  const td = document.createElement("td");
  td.textContent = text;
  return td;
}

function poseRows(p) {
  const rows = p.objects.map((o, i) => {
    const tr = document.createElement("tr");
    const verdict = p.not_picked_because[i];
    if (verdict == null) tr.className = "next";
    const u = o.uncertainty;
    const doubtful = p.doubtful.includes(i) ? " (doubtful)" : "";
    tr.append(cell(i), cell(o.obj_id), cell(fixed(o.score, 3)),
      cell(u ? fixed(u.rotation_sigma_rad * DEG_PER_RAD, 1) : "–"),
      cell(u ? fixed(u.translation_sigma_m * MM_PER_M, 1) : "–"),
      cell(o.visib_fract == null ? "–" : `${Math.round(o.visib_fract * 100)} %`),
      cell(verdictText(verdict) + doubtful));
    return tr;
  });
  for (const u of p.unposed) {
    const tr = document.createElement("tr");
    tr.className = "unposed";
    tr.append(cell(`mask ${u.mask_id}`), cell("–"), cell("–"), cell("–"), cell("–"), cell("–"),
      cell(`no pose: ${u.reason.replace(/_/g, " ")}${u.detail ? " (" + u.detail + ")" : ""}`));
    rows.push(tr);
  }
  return rows;
}

async function loadPoses(id) {
  try {
    const p = await json(`${API}/scenes/${id}/poses`);
    if (id !== selected) return;
    posesShown = id;
    $("poses-scene").textContent = `scene #${id}: ${p.objects.length} poses, ${p.unposed.length} unposed`;
    $("pose-rows").replaceChildren(...poseRows(p));
    const d = p.diagnostics;
    $("stage-total").textContent = d ? `${fixed(d.total_seconds, 2)} s wall` : "";
    drawBars($("stages"), d ? d.stages.map((s) => [s.stage, s.seconds]) : [], "s");
    if (!liveView()) await showPng($("overlay"), `${API}/scenes/${id}/overlay.png${layerQuery()}`);
  } catch (e) { message(`poses of scene #${id}: ${e.message}`, true); }
}

// Horizontal bars with labels (the stage times), one row per value.
function drawBars(svg, items, unit) {
  const h = Math.max(1, items.length) * STAGE_ROW_H;
  svg.setAttribute("viewBox", `0 0 ${CHART_W} ${h}`);
  const max = Math.max(...items.map(([, v]) => v), Number.MIN_VALUE);
  const barW = CHART_W - STAGE_LABEL_W - STAGE_VALUE_W;
  const kids = items.flatMap(([label, v], i) => [
    svgEl("text", { x: 0, y: (i + BASELINE) * STAGE_ROW_H }, label),
    svgEl("rect", { x: STAGE_LABEL_W, y: i * STAGE_ROW_H + BAR_GAP, height: STAGE_ROW_H - 2 * BAR_GAP,
      width: Math.max(1, (v / max) * barW) }),
    svgEl("text", { x: STAGE_LABEL_W + (v / max) * barW + LABEL_GAP, y: (i + BASELINE) * STAGE_ROW_H },
      `${v.toFixed(2)} ${unit}`),
  ]);
  svg.replaceChildren(...kids);
}

function svgEl(name, attrs, text) {
  const el = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  if (text !== undefined) el.textContent = text;
  return el;
}

// Act out a pick on the sim camera through the robot's API: GET next-pick, then POST picks
// with its instance (the sim camera removes that part, the tote re-settles, and the scene
// after it is captured and reasoned about). A real camera only observes such a pick.
async function actOutPick() {
  try {
    const next = await json(`${API}/next-pick`);
    const r = await json(`${API}/picks`, {
      method: "POST",
      headers: { "Content-Type": "application/json", ...authHeaders() },
      body: JSON.stringify({ scene_id: next.scene_id, instance: next.instance }),
    });
    message(`picked pose ${next.instance} of scene #${next.scene_id}` +
      (r.scene ? ` → scene #${r.scene.id}` : ""));
    if (r.scene) selectScene(r.scene.id, false);
    refreshPicks();
  } catch (e) { message(`pick failed: ${e.message}`, true); }
}

// ---- Operator charts: reasoning time, picks per hour, success rate ----

const reasoningTimes = []; // [scene id, seconds], oldest first

function recordReasoning(sceneId, seconds) {
  if (seconds == null || reasoningTimes.some(([id]) => id === sceneId)) return;
  reasoningTimes.push([sceneId, seconds]);
  if (reasoningTimes.length > CHART_SCENES) reasoningTimes.shift();
  $("reasoning-now").textContent = `${seconds.toFixed(2)} s`;
  drawColumns($("chart-reasoning"), reasoningTimes.map(([, s]) => s), null);
}

// Vertical bars over the chart's width (a null value: no bar); `top` fixes the scale (null:
// the largest value).
function drawColumns(svg, values, top) {
  svg.setAttribute("viewBox", `0 0 ${CHART_W} ${CHART_H}`);
  const max = top ?? Math.max(...values, Number.MIN_VALUE);
  const inner = CHART_H - CHART_PAD;
  const w = (CHART_W - CHART_PAD) / Math.max(values.length, 1);
  const kids = [svgEl("line", { class: "axis", x1: CHART_PAD, y1: inner, x2: CHART_W, y2: inner }),
    svgEl("text", { x: 0, y: CHART_PAD }, max.toPrecision(2))];
  values.forEach((v, i) => {
    if (v == null) return;
    const h = Math.max(1, (v / max) * (inner - CHART_PAD));
    kids.push(svgEl("rect", { x: CHART_PAD + i * w + BAR_GAP / 2, y: inner - h, width: Math.max(1, w - BAR_GAP), height: h }));
  });
  svg.replaceChildren(...kids);
}

// A pick counts as a success when the robot's feedback says so, else by its report.
const succeeded = (p) => (p.feedback ? p.feedback.result === "success" : p.success);

async function refreshPicks() {
  try {
    const page = await json(`${API}/picks?limit=${PICKS_PAGE}`);
    const now = Date.now();
    const bins = Array.from({ length: CHART_HOURS }, () => [0, 0]); // [picks, successes]
    for (const p of page.picks) {
      const age = Math.floor((now - p.time_unix_ms) / HOUR_MS);
      if (age < 0 || age >= CHART_HOURS) continue;
      const b = bins[CHART_HOURS - 1 - age];
      b[0] += 1;
      if (succeeded(p)) b[1] += 1;
    }
    drawColumns($("chart-picks"), bins.map(([n]) => n || null), null);
    drawColumns($("chart-success"), bins.map(([n, ok]) => (n ? ok / n : null)), 1);
    $("picks-now").textContent = `${bins[CHART_HOURS - 1][0]} in the last hour`;
    const ok = page.picks.filter(succeeded).length;
    $("success-now").textContent = page.picks.length
      ? `${Math.round((100 * ok) / page.picks.length)} % of ${page.picks.length}` : "no picks";
  } catch (e) { /* status badge already reports an unreachable server */ }
}

function showView() {
  if (!liveView() && selected != null) loadPoses(selected);
}

function followEvents() {
  const es = new EventSource(`${API}/events`);
  es.onopen = () => setBadge($("conn"), "events: live", "ok");
  es.onerror = () => setBadge($("conn"), "events: reconnecting", "bad");
  for (const kind of ["scene_created", "scene_deleted", "lagged"]) {
    es.addEventListener(kind, () => refreshScenes());
  }
  es.addEventListener("poses_ready", (ev) => {
    const e = JSON.parse(ev.data);
    anyPoses = true;
    recordReasoning(e.scene_id, e.seconds);
    if (selected == null || e.scene_id >= selected) selectScene(e.scene_id, true);
    refreshScenes();
  });
  for (const kind of ["pick", "pick_result"]) es.addEventListener(kind, () => refreshPicks());
}

$("token").value = localStorage.getItem("glint-token") || "";
$("capture").onclick = capture;
$("act-pick").onclick = actOutPick;
$("view-scene").onchange = showView;
$("view-live").onchange = showView;
$("layer-masks").onchange = showView;
$("prev").onclick = () => { offset = Math.max(0, offset - PAGE); refreshScenes(); };
$("next").onclick = () => { offset += PAGE; refreshScenes(); };
pollImage($("live-rgb"), "rgb.png");
pollImage($("live-depth"), "depth.png");
pollImage($("overlay"), () => `overlay.png${layerQuery()}`, () => hasFrame && anyPoses && liveView());
refreshStatus(); setInterval(refreshStatus, STATUS_PERIOD_MS);
refreshMetrics(); setInterval(refreshMetrics, METRICS_PERIOD_MS);
refreshPicks();
refreshScenes();
followEvents();
