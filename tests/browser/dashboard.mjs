// glint dashboard in a real headless Chromium (Debian's `chromium`, driven by playwright-core).
//
//   node dashboard.mjs --url http://127.0.0.1:PORT/ --token TOKEN --screenshot OUT.png
//                      [--chromium /usr/bin/chromium] [--timeout-ms 90000]
//
// tests/dashboard.rs starts a real `glint` server with the simulated camera and runs this.
// Checks, in order: the page loads; the live colour and depth images are painted (non-zero
// natural size, pixels that are not all one colour); the status badges show a streaming
// camera, an fps figure, a store figure and a live event stream; the metrics panel shows the
// camera counters; a capture through the page's own form adds a scene to the list over the
// event stream, and its thumbnail loads; once the reasoning worker announces poses_ready the
// pose view shows that scene: the overlay is painted (more than one colour, natural size =
// the colour image's) with pose contours (score-ramp pixels that the plain colour image does
// not have), the table lists at least one pose row with its score and pick verdict, and the
// stage times are drawn; "Act out pick" picks on the sim camera and the pick charts count it.
// Any console error, uncaught page error, failed
// request or HTTP error response fails the run. A full-page screenshot goes to --screenshot
// (also on failure, when the page got that far). Exit status 0 = pass, 1 = a check failed,
// 2 = bad arguments.
import { chromium } from "playwright-core";

const USAGE =
  "usage: node dashboard.mjs --url URL --token TOKEN --screenshot PATH [--chromium PATH] [--timeout-ms N]";

function parseArgs(argv) {
  const opts = { chromium: process.env.GLINT_CHROMIUM || "/usr/bin/chromium", timeoutMs: 90000 };
  for (let i = 0; i < argv.length; i += 2) {
    const [key, value] = [argv[i], argv[i + 1]];
    if (value === undefined) throw new Error(`${key} needs a value`);
    switch (key) {
      case "--url": opts.url = value; break;
      case "--token": opts.token = value; break;
      case "--screenshot": opts.screenshot = value; break;
      case "--chromium": opts.chromium = value; break;
      case "--timeout-ms": opts.timeoutMs = Number(value); break;
      default: throw new Error(`unknown option ${key}`);
    }
  }
  for (const k of ["url", "token", "screenshot"]) {
    if (!opts[k]) throw new Error(`--${k} is required`);
  }
  if (!(opts.timeoutMs > 0)) throw new Error("--timeout-ms must be a positive number");
  return opts;
}

// The launch flags this machine's Chromium needs (closed network, no GPU, running as root).
const CHROMIUM_ARGS = [
  "--headless",
  "--no-sandbox",
  "--disable-gpu",
  "--disable-quic",
  "--no-first-run",
  "--disable-background-networking",
  "--disable-component-update",
  "--disable-sync",
];

// Runs in the page: whether the overlay is painted at the colour image's size and differs
// from the scene's plain colour image (the contours), counting the differing pixels.
async function overlayDiffers(sceneId) {
  const overlay = document.getElementById("overlay");
  const plain = new Image();
  plain.src = `api/v1/scenes/${sceneId}/rgb.png`;
  await plain.decode();
  const pixels = (img) => {
    const c = document.createElement("canvas");
    c.width = img.naturalWidth;
    c.height = img.naturalHeight;
    const ctx = c.getContext("2d");
    ctx.drawImage(img, 0, 0);
    return ctx.getImageData(0, 0, c.width, c.height).data;
  };
  const [a, b] = [pixels(overlay), pixels(plain)];
  let differing = 0;
  for (let i = 0; i < a.length; i += 4) {
    if (a[i] !== b[i] || a[i + 1] !== b[i + 1] || a[i + 2] !== b[i + 2]) differing += 1;
  }
  return { overlay: [overlay.naturalWidth, overlay.naturalHeight],
    plain: [plain.naturalWidth, plain.naturalHeight], differing };
}

// Runs in the page: whether <img id> is loaded and painted with more than one colour.
function paintedImage(selector) {
  const img = document.querySelector(selector);
  if (!img || !img.complete || img.naturalWidth === 0 || img.naturalHeight === 0) return null;
  const canvas = document.createElement("canvas");
  canvas.width = Math.min(img.naturalWidth, 256);
  canvas.height = Math.min(img.naturalHeight, 256);
  const ctx = canvas.getContext("2d");
  ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
  const px = ctx.getImageData(0, 0, canvas.width, canvas.height).data;
  const colours = new Set();
  for (let i = 0; i < px.length && colours.size < 16; i += 4 * 7) {
    colours.add((px[i] << 16) | (px[i + 1] << 8) | px[i + 2]);
  }
  const r = img.getBoundingClientRect();
  return {
    natural: [img.naturalWidth, img.naturalHeight],
    shown: [Math.round(r.width), Math.round(r.height)],
    colours: colours.size,
  };
}

async function main() {
  let opts;
  try {
    opts = parseArgs(process.argv.slice(2));
  } catch (e) {
    console.error(`${e.message}\n${USAGE}`);
    return 2;
  }
  const started = Date.now();
  const problems = []; // console errors, page errors, failed requests, HTTP errors
  let closing = false; // requests cut off by closing the browser are not failures
  const problem = (text) => { if (!closing) problems.push(text); };
  const report = {};
  const step = (name, value) => {
    report[name] = value;
    console.log(`ok  ${name}: ${JSON.stringify(value)}  (+${Date.now() - started} ms)`);
  };

  const browser = await chromium.launch({
    executablePath: opts.chromium,
    headless: true,
    args: CHROMIUM_ARGS,
    timeout: opts.timeoutMs,
  });
  let page;
  try {
    const context = await browser.newContext({ viewport: { width: 1280, height: 900 } });
    page = await context.newPage();
    page.setDefaultTimeout(opts.timeoutMs);
    page.on("console", (m) => {
      if (m.type() === "error") problem(`console error: ${m.text()} (${m.location().url})`);
    });
    page.on("pageerror", (e) => problem(`page error: ${e.message}`));
    page.on("requestfailed", (r) =>
      problem(`request failed: ${r.method()} ${r.url()}: ${r.failure()?.errorText}`));
    page.on("response", (r) => {
      if (r.status() >= 400) problem(`HTTP ${r.status()}: ${r.request().method()} ${r.url()}`);
    });

    const resp = await page.goto(opts.url, { waitUntil: "load" });
    if (!resp || resp.status() !== 200) throw new Error(`dashboard answered ${resp && resp.status()}`);
    const title = await page.title();
    if (title !== "glint") throw new Error(`page title is ${JSON.stringify(title)}, not "glint"`);
    step("loaded", { status: resp.status(), title });

    // Live frames: both images painted, with real content.
    for (const id of ["#live-rgb", "#live-depth"]) {
      const h = await page.waitForFunction(paintedImage, id);
      const info = await h.jsonValue();
      if (info.colours < 2) throw new Error(`${id} is painted in one colour only`);
      if (info.shown[0] === 0 || info.shown[1] === 0) throw new Error(`${id} is not visible`);
      step(`live ${id.slice(6)}`, info);
    }

    // Status badges.
    await page.waitForFunction(() =>
      document.getElementById("camera-state").textContent === "camera: streaming" &&
      /^\d+(\.\d)? fps$/.test(document.getElementById("fps").textContent) &&
      /^store: \d+ scenes, [\d.]+ MB$/.test(document.getElementById("store").textContent) &&
      document.getElementById("conn").textContent === "events: live");
    const badges = await page.$$eval("header .badge", (els) => els.map((e) => e.textContent));
    step("status", badges);

    // Metrics panel: the camera counters are there, the histogram buckets are not.
    await page.waitForFunction(() => /^glint_camera_frames_total \d+/m.test(
      document.getElementById("metrics").textContent));
    const metrics = await page.$eval("#metrics", (e) => e.textContent);
    if (metrics.includes("_bucket")) throw new Error("metrics panel shows histogram buckets");
    step("metrics", metrics.split("\n").filter((l) => l.startsWith("glint_camera_")));

    // Capture through the form; the event stream refreshes the list; the thumbnail loads.
    const before = await page.$$eval("#scenes .scene", (els) => els.length);
    await page.fill("#token", opts.token);
    await page.fill("#note", "browser test");
    await page.click("#capture");
    await page.waitForFunction(() => /^captured scene #\d+$/.test(
      document.getElementById("message").textContent));
    const message = await page.$eval("#message", (e) => e.textContent);
    const id = message.split("#")[1];
    const card = `#scenes .scene img[alt="scene ${id}"]`;
    const thumb = await (await page.waitForFunction(paintedImage, card)).jsonValue();
    if (thumb.colours < 2) throw new Error("the scene thumbnail is painted in one colour only");
    const scenes = await page.$$eval("#scenes .scene .meta", (els) => els.map((e) => e.textContent));
    if (scenes.length !== before + 1) {
      throw new Error(`scene list has ${scenes.length} cards after one capture, was ${before}`);
    }
    if (!scenes.some((s) => s.startsWith(`#${id} `) && s.includes("browser test"))) {
      throw new Error(`scene #${id} with its note is not listed: ${JSON.stringify(scenes)}`);
    }
    await page.waitForFunction(() => /^\d+ total$/.test(document.getElementById("scene-count").textContent));
    step("capture", { message, thumbnail: thumb, scenes,
      count: await page.$eval("#scene-count", (e) => e.textContent) });

    // Poses of that scene (poses_ready over the event stream): overlay, table, stage times.
    await page.waitForFunction((sid) => new RegExp(`^scene #${sid}: [1-9]\\d* poses`).test(
      document.getElementById("poses-scene").textContent), id);
    const liveSize = (await (await page.waitForFunction(paintedImage, "#live-rgb")).jsonValue()).natural;
    const overlay = await (await page.waitForFunction(paintedImage, "#overlay")).jsonValue();
    if (overlay.colours < 2) throw new Error("the overlay is painted in one colour only");
    if (overlay.natural.join("x") !== liveSize.join("x")) {
      throw new Error(`overlay is ${overlay.natural.join("x")}, the colour image ${liveSize.join("x")}`);
    }
    const diff = await page.evaluate(overlayDiffers, id);
    if (diff.differing === 0) throw new Error("the overlay shows no contours");
    const rows = await page.$$eval("#pose-rows tr", (trs) =>
      trs.map((tr) => [...tr.children].map((td) => td.textContent)));
    const posed = rows.filter((r) => /^\d+$/.test(r[0]) && /^\d\.\d{3}$/.test(r[2]));
    if (posed.length < 1) throw new Error(`the pose table lists no pose: ${JSON.stringify(rows)}`);
    const stages = await page.$$eval("#stages rect", (rs) => rs.length);
    if (stages < 1) throw new Error("no stage times drawn");
    step("poses", { overlay, diff, rows, stages,
      title: await page.$eval("#poses-scene", (e) => e.textContent) });

    // The mask layer (issue #17): the masks the scene was reasoned with, tinted under the
    // contours, so more pixels differ from the plain image than with the contours alone.
    await page.check("#layer-masks");
    await page.waitForFunction(() =>
      /overlay\.png\?layer=masks$/.test(document.getElementById("overlay").dataset.source || ""));
    await page.waitForFunction(paintedImage, "#overlay");
    const masked = await page.evaluate(overlayDiffers, id);
    if (masked.differing <= diff.differing) {
      throw new Error(`the mask layer adds nothing: ${masked.differing} vs ${diff.differing} pixels`);
    }
    step("mask layer", masked);
    await page.uncheck("#layer-masks");

    // Act out the offered pick on the sim camera; the pick charts count it.
    await page.click("#act-pick");
    await page.waitForFunction(() => /^picked pose \d+ of scene #\d+/.test(
      document.getElementById("message").textContent));
    await page.waitForFunction(() =>
      document.getElementById("picks-now").textContent === "1 in the last hour" &&
      document.querySelectorAll("#chart-picks rect").length === 1);
    step("pick", { message: await page.$eval("#message", (e) => e.textContent),
      charts: await page.$$eval(".charts figcaption", (els) => els.map((e) => e.textContent)) });

    // The live toggle: the overlay follows the live frame (with the newest poses).
    await page.check("#view-live");
    await page.waitForFunction(() =>
      /live\/overlay\.png$/.test(document.getElementById("overlay").dataset.source || ""));
    const live = await (await page.waitForFunction(paintedImage, "#overlay")).jsonValue();
    if (live.natural.join("x") !== liveSize.join("x")) throw new Error("live overlay size");
    step("live overlay", live);

    // Let a few more live refreshes and a status poll happen, so late errors show up too.
    await page.waitForTimeout(1500);
    await page.screenshot({ path: opts.screenshot, fullPage: true });
    step("screenshot", opts.screenshot);
  } catch (e) {
    problems.push(`check failed: ${e.message.split("\n")[0]}`);
    if (page) await page.screenshot({ path: opts.screenshot, fullPage: true }).catch(() => {});
  } finally {
    closing = true;
    await browser.close();
  }
  if (problems.length) {
    // The same failure repeats with every poll: print each once (query strings dropped).
    const counts = new Map();
    for (const p of problems) {
      const key = p.replace(/\?[^\s)]*/g, "");
      counts.set(key, (counts.get(key) || 0) + 1);
    }
    for (const [p, n] of counts) console.error(`FAIL ${p}${n > 1 ? ` (x${n})` : ""}`);
    return 1;
  }
  console.log(`dashboard ok in ${Date.now() - started} ms`);
  return 0;
}

process.exitCode = await main().catch((e) => {
  console.error(`FAIL ${e.stack || e}`);
  return 1;
});
