// The finished incisions, one card each, on one shared force axis in newtons so cuts compare at a
// glance. A card appears with the counter, from the `incision` event itself (its whole cut in
// `profile_n`); cards known only from the `hello` snapshot, or events without a profile, draw the
// stored profile once it is fetched. Steadiness comes from the feedback endpoint afterwards.
import { api } from "./api.js";
import { el } from "./dom.js";

const COLORS = { incision: "#009e73", band: "rgba(0, 158, 115, 0.14)", alarm: "#d55e00" };
const PLOT_CONFIG = { responsive: true, displaylogo: false, displayModeBar: false, staticPlot: true };
const AXIS_FONT = { size: 13 };

const fmtN = (value) => (value === null || value === undefined ? "–" : `${value.toFixed(2)} N`);

// A stored profile without the zeros the segmenter pads after the end of the cut.
function trimmed(values) {
  let end = values.length;
  while (end > 1 && values[end - 1] === 0) end -= 1;
  return values.slice(0, end);
}

export class IncisionCards {
  constructor(container, trialId) {
    this.container = container;
    this.trialId = trialId;
    this.cards = new Map(); // index -> { card, plot, values, steadiness, peak, mean }
    this.band = null;
    this.alarm = null;
    this.low = 0;
    this.top = 1;
    this.fetching = null;
    this.again = false;
  }

  setGuides(band, alarm) {
    this.band = band;
    this.alarm = alarm;
    this.rescale();
    for (const entry of this.cards.values()) if (entry.values) this.draw(entry);
  }

  // An incision from a live event or the hello snapshot (known fields only are used).
  add(incision) {
    let entry = this.cards.get(incision.index);
    if (!entry) {
      entry = this.createCard(incision);
      this.cards.set(incision.index, entry);
    }
    if (incision.peak_n !== undefined && incision.peak_n !== null) entry.peak.textContent = fmtN(incision.peak_n);
    if (incision.mean_n !== undefined && incision.mean_n !== null) entry.mean.textContent = fmtN(incision.mean_n);
    if (Array.isArray(incision.profile_n) && incision.profile_n.length > 1 && !entry.values) {
      const duration = incision.duration_s || incision.profile_n.length / 30;
      const step = duration / (incision.profile_n.length - 1);
      this.plot(entry, incision.profile_n.map((_, k) => k * step), incision.profile_n, "N");
    }
    this.refresh();
  }

  createCard(incision) {
    const index = incision.index;
    const plot = el("div", { id: `incision-plot-${index}`, class: "mini-plot", "aria-label": `force of incision ${index}` });
    const peak = el("dd", {}, "–");
    const mean = el("dd", {}, "–");
    const steadiness = el("dd", {}, "…");
    const card = el(
      "article",
      { class: "incision", "data-index": index },
      el("h3", {}, `Incision ${index} · ${incision.side} cut of excision ${incision.excision ?? incision.excision_number}`),
      plot,
      el("dl", {}, el("dt", {}, "Peak"), peak, el("dt", {}, "Mean"), mean, el("dt", {}, "Steadiness"), steadiness),
    );
    const later = [...this.cards.keys()].filter((k) => k > index).sort((a, b) => a - b)[0];
    if (later === undefined) this.container.append(card);
    else this.cards.get(later).card.before(card);
    return { card, plot, peak, mean, steadiness, values: null, times: null, unit: "N", hasSteadiness: false };
  }

  // Fetch what cards still lack (stored profiles, steadiness); one request pair at a time.
  refresh() {
    if (this.fetching) {
      this.again = true;
      return;
    }
    const missing = [...this.cards.values()];
    if (!missing.some((e) => !e.values || !e.hasSteadiness)) return;
    this.fetching = this.fetchMissing()
      .catch(() => {}) // the next incision or reconnect tries again; the card shows "…"
      .finally(() => {
        this.fetching = null;
        if (this.again) {
          this.again = false;
          this.refresh();
        }
      });
  }

  async fetchMissing() {
    const needProfiles = [...this.cards.values()].some((e) => !e.values);
    const [incisions, feedback] = await Promise.all([
      needProfiles ? api(`/trials/${this.trialId}/incisions`) : Promise.resolve([]),
      api(`/trials/${this.trialId}/incisions/feedback`),
    ]);
    for (const incision of incisions) {
      const entry = this.cards.get(incision.index);
      if (!entry || entry.values) continue;
      const values = trimmed(incision.force_n ?? incision.force_normalised);
      this.plot(entry, values.map((_, k) => k / incision.sample_rate_hz), values, incision.force_n ? "N" : "norm.");
    }
    for (const fb of feedback) {
      const entry = this.cards.get(fb.index);
      if (!entry) continue;
      if (fb.peak_n !== null) entry.peak.textContent = fmtN(fb.peak_n);
      if (fb.mean_n !== null) entry.mean.textContent = fmtN(fb.mean_n);
      entry.steadiness.textContent = `${Math.round(fb.steadiness_percentile)}th percentile`;
      entry.hasSteadiness = true;
    }
  }

  plot(entry, times, values, unit) {
    entry.times = times;
    entry.values = values;
    entry.unit = unit;
    if (this.rescale()) {
      for (const other of this.cards.values()) if (other.values && other !== entry) this.draw(other);
    }
    this.draw(entry);
  }

  // One y-range for every card: returns whether it changed.
  rescale() {
    let low = 0;
    let top = Math.max(1, this.band ? this.band.high : 0, this.alarm ?? 0);
    for (const entry of this.cards.values()) {
      if (!entry.values || entry.unit !== "N") continue;
      for (const v of entry.values) {
        if (v < low) low = v;
        if (v > top) top = v;
      }
    }
    top *= 1.1;
    const changed = top !== this.top || low !== this.low;
    this.low = low;
    this.top = top;
    return changed;
  }

  draw(entry) {
    const newtons = entry.unit === "N";
    const shapes = [];
    if (newtons && this.band) {
      shapes.push({ type: "rect", xref: "paper", x0: 0, x1: 1, y0: this.band.low, y1: this.band.high, fillcolor: COLORS.band, line: { width: 0 } });
    }
    if (newtons && this.alarm !== null) {
      shapes.push({ type: "line", xref: "paper", x0: 0, x1: 1, y0: this.alarm, y1: this.alarm, line: { color: COLORS.alarm, dash: "dash", width: 1.5 } });
    }
    window.Plotly.react(entry.plot, [{ x: entry.times, y: entry.values, mode: "lines", line: { color: COLORS.incision, width: 2 } }], {
      margin: { l: 48, r: 8, t: 4, b: 38 },
      xaxis: { title: { text: "time (s)", font: AXIS_FONT }, tickfont: AXIS_FONT, rangemode: "tozero" },
      yaxis: { title: { text: newtons ? "force (N)" : "force (norm.)", font: AXIS_FONT }, tickfont: AXIS_FONT, range: newtons ? [this.low, this.top] : undefined },
      shapes,
      showlegend: false,
    }, PLOT_CONFIG);
  }
}
