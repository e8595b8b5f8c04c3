// Loads a guidance report.html in headless Chromium and checks its interactive plots:
// no console errors, every chart's canvas drawn, zooming one panel moves its linked partners,
// the time/distance switch redraws. Prints one JSON object (and exits 1 when a check fails).
//
//   npm ci --prefix scripts/browser          # once (playwright-core only; no browser download)
//   node scripts/browser/check_report.mjs out/fig20/report.html [--screenshot FILE.png [--figure KEY] [--zoom LO,HI]]
//
// --zoom sets the figure's x range (through its first panel: the others follow) before the
// screenshot.
//
// The browser is Debian's (`apt-get install chromium`), or $CHROMIUM.
import { chromium } from "playwright-core";
import { statSync } from "node:fs";
import { resolve } from "node:path";
import { pathToFileURL } from "node:url";

const args = process.argv.slice(2);
const valued = ["--screenshot", "--figure", "--zoom"];
const file = args.find((a, i) => !a.startsWith("--") && !valued.includes(args[i - 1]));
const opt = (name) => (args.includes(name) ? args[args.indexOf(name) + 1] : undefined);
if (!file) {
  console.error("usage: check_report.mjs REPORT.html [--screenshot FILE.png [--figure KEY]]");
  process.exit(64);
}
const path = resolve(file);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-extensions", "--no-first-run"],
});
const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
const errors = [];
page.on("console", (m) => { if (m.type() === "error") errors.push("console: " + m.text()); });
page.on("pageerror", (e) => errors.push("page: " + e.message));
page.on("requestfailed", (r) => errors.push("request failed: " + r.url()));
const t0 = Date.now();
await page.goto(pathToFileURL(path).href, { waitUntil: "load" });
await page.waitForFunction(() => Array.isArray(window.guidancePlots), null, { timeout: 30000 });
const loadMs = Date.now() - t0;
const drawMs = await page.evaluate(() => window.guidanceDrawMs);

// Every chart has drawn something: more than a handful of distinct pixel colours.
const drawn = await page.evaluate(() => {
  return window.guidancePlots.map((p) => {
    const c = p.plot ? p.plot.ctx.canvas : p.canvas;
    const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    const colours = new Set();
    let inked = 0;
    for (let i = 0; i < d.length; i += 16) {
      const a = d[i + 3];
      if (a > 0 && !(d[i] > 250 && d[i + 1] > 250 && d[i + 2] > 250)) inked++;
      colours.add((d[i] << 16) | (d[i + 1] << 8) | d[i + 2] | (a << 24));
    }
    return { figure: p.figure, panel: p.panel, inked, colours: colours.size, w: c.width, h: c.height };
  });
});
const blank = drawn.filter((d) => d.inked < 50 || d.colours < 3);

const shot = opt("--screenshot");
if (shot) {
  const key = opt("--figure");
  const el = key ? await page.$(`.iplot[data-figure="${key}"]`) : null;
  const zoom = opt("--zoom");
  if (zoom && key) {
    const [lo, hi] = zoom.split(",").map(Number);
    await page.evaluate(async ([k, lo, hi]) => {
      const p = window.guidancePlots.find((p) => p.figure === k && p.plot);
      p.plot.setScale("x", { min: lo, max: hi });
      await new Promise((r) => setTimeout(r, 200));
    }, [key, lo, hi]);
  }
  if (el) {
    // The first panels of the figure, before any zoom.
    const box = await el.evaluate((e) => { const r = e.getBoundingClientRect(); return { x: r.left + scrollX, y: r.top + scrollY, width: r.width, height: r.height }; });
    await page.screenshot({ path: shot, clip: { x: box.x, y: box.y, width: box.width, height: Math.min(box.height, 820) }, fullPage: true });
  } else {
    await page.screenshot({ path: shot, fullPage: false });
  }
}
// Zoom the first panel of each multi-panel figure to a tenth of its range: the others follow.
const linked = await page.evaluate(async () => {
  const byFig = {};
  window.guidancePlots.filter((p) => p.plot).forEach((p) => (byFig[p.figure] = byFig[p.figure] || []).push(p.plot));
  const figs = Object.entries(byFig).filter(([, ps]) => ps.length > 1);
  const zooms = figs.map(([, ps]) => {
    const x = ps[0].scales.x, lo = x.min + 0.45 * (x.max - x.min), hi = x.min + 0.55 * (x.max - x.min);
    ps[0].setScale("x", { min: lo, max: hi });
    return [lo, hi];
  });
  // uPlot commits scale changes in a microtask: let them land.
  await new Promise((r) => setTimeout(r, 100));
  return figs.map(([fig, ps], k) => {
    const [lo, hi] = zooms[k];
    const moved = ps.slice(1).filter((o) => Math.abs(o.scales.x.min - lo) < 1e-6 * Math.abs(hi - lo) + 1e-9 && Math.abs(o.scales.x.max - hi) < 1e-6 * Math.abs(hi - lo) + 1e-9).length;
    return { figure: fig, panels: ps.length, followed: moved, zoom: [lo, hi] };
  });
});
const unlinked = linked.filter((l) => l.followed !== l.panels - 1);

// The time/distance switch (where there is one) redraws with the other x axis.
let switched = null;
if (await page.$('input[name="xmode"][value="d"]')) {
  const before = await page.evaluate(() => window.guidancePlots.filter((p) => p.plot).map((p) => p.plot.data[0][p.plot.data[0].length - 1]));
  await page.check('input[name="xmode"][value="d"]');
  const after = await page.evaluate(() => window.guidancePlots.filter((p) => p.plot).map((p) => p.plot.data[0][p.plot.data[0].length - 1]));
  switched = { charts: after.length, changed: after.filter((v, i) => v !== before[i]).length };
  await page.check('input[name="xmode"][value="t"]');
}

await browser.close();

const result = {
  file: path,
  bytes: statSync(path).size,
  load_ms: loadMs,
  draw_ms: drawMs == null ? null : Math.round(drawMs),
  charts: drawn.length,
  blank,
  errors,
  linked,
  switched,
};
result.ok = errors.length === 0 && blank.length === 0 && unlinked.length === 0 && drawn.length > 0 &&
  (switched === null || switched.changed === switched.charts);
console.log(JSON.stringify(result));
process.exit(result.ok ? 0 : 1);
