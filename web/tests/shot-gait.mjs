// Screenshot of a run page's stride viewer, for a person to look at:
//   node shot-gait.mjs URL RUN FRAME OUT.png
// Seeks the first fixed-speed viewer to FRAME and saves that viewer alone.
import { chromium } from "playwright-core";

const [base, run, frame, out] = process.argv.slice(2);
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  await page.goto(`${base}/#/run/${run}`);
  const viewer = `.gait[data-protocol="fixed_speed"][data-speed="1"]`;
  await page.waitForSelector(`${viewer}[data-frames]`, { timeout: 20000 });
  await page.$eval(`${viewer} .gait-slider`, (s, v) => {
    s.value = String(v);
    s.dispatchEvent(new Event("input"));
  }, Number(frame));
  await page.locator(viewer).screenshot({ path: out });
  console.log(`saved ${out}`);
} finally {
  await browser.close();
}
