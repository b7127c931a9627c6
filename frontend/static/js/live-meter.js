// The force meter, readable from 1.5 m: the current force as a large number in newtons and a
// vertical bar against the surgeons' band of peak force and the instructor's alarm. The bar's
// colour and the words under the number say where the force is (not colour alone); crossing the
// alarm turns it vermillion until the force falls below 90 % of the alarm (no flicker). The
// number is the trace's last point, sign included: a zero taken under load reads negative at
// rest, never "0.00 N, At rest" beside a trace at -4 N.
import { el, fill } from "./dom.js";

const HYSTERESIS = 0.9;
const REST_N = 0.1; // within this of zero the words say "At rest"
const WORDS = {
  negative: "Below zero: lift the blade and tare",
  alarm: "Above the alarm: ease off",
  above: "Above the surgeons' range",
  band: "In the surgeons' range",
  below: "Below the surgeons' range",
  none: "Current force",
};

function niceStep(top) {
  for (const step of [0.5, 1, 2, 5, 10, 20, 50]) if (top / step <= 6) return step;
  return 100;
}

const fmt = (value) => value.toFixed(value < 10 ? 2 : 1);

export class ForceMeter {
  constructor(container) {
    this.number = el("span", { id: "force-now", class: "meter-value" }, "–");
    this.words = el("p", { id: "meter-state", class: "meter-state" }, "Waiting for data");
    this.fill = el("div", { class: "meter-fill" });
    this.band = el("div", { class: "meter-band", hidden: true });
    this.alarmLine = el("div", { class: "meter-alarm", hidden: true }, el("span"));
    this.ticks = el("div", { class: "meter-ticks", "aria-hidden": "true" });
    this.bar = el(
      "div",
      { class: "meter-bar", role: "meter", "aria-label": "current force (N)", "aria-valuemin": "0" },
      this.ticks, this.band, this.fill, this.alarmLine,
    );
    this.legend = el("p", { class: "meter-legend muted" });
    this.root = container;
    container.classList.add("meter");
    fill(container,
      el("div", { class: "meter-number", "aria-live": "off" }, this.number, el("span", { class: "meter-unit" }, "N")),
      this.words, this.bar, this.legend,
    );
    this.target = null;
    this.alarm = null;
    this.top = null;
    this.over = false;
    this.crossings = 0;
    container.dataset.level = "none";
    container.dataset.alarm = "off";
    container.dataset.crossings = "0";
  }

  // band: { low, high, source } | null; alarm: newtons | null.
  configure(band, alarm) {
    this.target = band;
    this.alarm = alarm;
    const main = [];
    if (band) main.push(`Green band: the surgeons' peak force, ${fmt(band.low)}–${fmt(band.high)} N.`);
    if (alarm !== null) main.push(`Alarm at ${fmt(alarm)} N.`);
    fill(this.legend,
      el("span", {}, main.join(" ")),
      band ? el("span", { class: "meter-source" }, band.source) : "",
    );
    this.top = null;
  }

  // Rescale the bar to [0, top] N (the trace's upper limit, so both read alike).
  scale(top) {
    if (top === this.top) return;
    this.top = top;
    this.bar.setAttribute("aria-valuemax", top.toFixed(2));
    const step = niceStep(top);
    const ticks = [];
    for (let v = 0; v <= top + 1e-9; v += step) {
      const tick = el("div", { class: "meter-tick" }, el("span", {}, `${v} N`));
      tick.style.bottom = `${(100 * v) / top}%`;
      ticks.push(tick);
    }
    fill(this.ticks, ticks);
    this.band.hidden = !this.target;
    if (this.target) {
      this.band.style.bottom = `${(100 * Math.min(this.target.low, top)) / top}%`;
      this.band.style.height = `${(100 * (Math.min(this.target.high, top) - Math.min(this.target.low, top))) / top}%`;
    }
    this.alarmLine.hidden = this.alarm === null;
    if (this.alarm !== null) {
      this.alarmLine.style.bottom = `${(100 * Math.min(this.alarm, top)) / top}%`;
      this.alarmLine.firstChild.textContent = `alarm ${fmt(this.alarm)} N`;
    }
  }

  // Show `now` (N); `peak` is the largest force since the last update. Returns true when this
  // update crossed the alarm upwards (the caller may sound it).
  update(now, peak) {
    this.number.textContent = fmt(Math.abs(now) < 0.005 ? 0 : now);
    const clamped = Math.min(Math.max(now, 0), this.top || 1);
    this.fill.style.height = `${(100 * clamped) / (this.top || 1)}%`;
    this.bar.setAttribute("aria-valuenow", now.toFixed(2));
    let crossed = false;
    if (this.alarm !== null) {
      if (!this.over && peak > this.alarm) {
        this.over = true;
        crossed = true;
        this.crossings += 1;
        this.root.dataset.crossings = String(this.crossings);
      } else if (this.over && now < this.alarm * HYSTERESIS) {
        this.over = false;
      }
    }
    this.root.dataset.alarm = this.alarm === null ? "off" : this.over ? "over" : "under";
    this.root.dataset.level = this.levelOf(now);
    const resting = Math.abs(now) < REST_N && !this.over;
    this.words.textContent = resting ? "At rest" : WORDS[this.root.dataset.level];
    return crossed;
  }

  // The feedback schedule hides the force now: no number, an empty bar, and why in words.
  quiet(words) {
    this.number.textContent = "–";
    this.fill.style.height = "0%";
    this.bar.removeAttribute("aria-valuenow");
    this.root.dataset.level = "quiet";
    this.words.textContent = words;
  }

  levelOf(now) {
    if (this.over) return "alarm";
    if (now <= -REST_N) return "negative";
    if (!this.target) return "none";
    if (now > this.target.high) return "above";
    return now >= this.target.low ? "band" : "below";
  }
}
