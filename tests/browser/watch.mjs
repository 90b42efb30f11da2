// Keeps a view page open in headless chromium until the run it shows is
// over, for benches/view.rs; prints the frames the page drew and over how
// long, as one JSON line.
//
//   node watch.mjs URL
import { chromium } from "playwright-core";

const [url] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  // A user's browser is up before they open the page: chromium's own
  // start-up (about a second of both cores here) is not the view's cost,
  // so it is over before the page opens and the run starts.
  await page.goto("about:blank");
  await new Promise((settled) => setTimeout(settled, 3000));
  await page.goto(url);
  await page.waitForFunction(() => window.viewState && viewState.frames > 0, null, { timeout: 60000 });
  const started = Date.now();
  // The end, or the socket gone before it (then this run does not count).
  await page.waitForFunction(() => viewState.state === "run complete" || viewState.state.startsWith("disconnected"), null, {
    timeout: 600000,
    polling: 200,
  });
  const state = await page.evaluate(() => viewState.state);
  if (state !== "run complete") throw new Error(`the page ended ${state}`);
  const seconds = (Date.now() - started) / 1000;
  const frames = await page.evaluate(() => viewState.frames);
  console.log(JSON.stringify({ frames, seconds }));
} finally {
  await browser.close();
}
