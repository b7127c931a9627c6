// The feedback schedule the trial records under (the hello's `feedback`, stored with the trial
// when it was created): what the live page may show while it records. continuous: everything;
// bandwidth: the force only while it is above the band stored with the trial (its top is the
// instructor's alarm if set, else the surgeons' 90th percentile of peak force) and a card only
// for an incision whose peak is outside the band; faded: the force and card
// only on the incisions the server lists (a share that falls with each completed practice trial);
// summary and none: nothing while recording (for a trainee the server sends no force at all).

const WORDS = {
  continuous: "continuous",
  bandwidth: "bandwidth (only outside the band)",
  faded: "faded",
  summary: "summary after the trial",
  none: "none",
};

export class FeedbackSchedule {
  // feedback: the hello's `feedback`, or undefined from an older server (then continuous).
  constructor(feedback) {
    const f = feedback || { kind: "continuous", shown_incisions: null, band_n: null, retention_test: false };
    this.kind = f.kind;
    this.band = f.band_n;
    this.shown = f.shown_incisions ? new Set(f.shown_incisions) : null;
    this.share = f.faded_share;
    this.retention = f.retention_test;
    this.withheld = Boolean(f.withheld);
  }

  // Whether any force is drawn while the trial records.
  get live() {
    return this.kind !== "none" && this.kind !== "summary";
  }

  // Whether the force `now` (N) is shown while incision `next` (1-based) is the one being cut.
  showsNow(now, next) {
    if (!this.live) return false;
    if (this.kind === "bandwidth") return this.band !== null && now > this.band.high;
    if (this.kind === "faded") return this.shown.has(next);
    return true;
  }

  // Whether a finished incision gets its card while the trial records.
  showsCard(incision) {
    if (!this.live) return false;
    if (this.kind === "bandwidth") {
      const peak = incision.peak_n;
      return this.band !== null && peak !== null && peak !== undefined && (peak < this.band.low || peak > this.band.high);
    }
    if (this.kind === "faded") return this.shown.has(incision.index);
    return true;
  }

  // What the meter says while the force is not shown.
  get quietWords() {
    if (this.kind === "bandwidth") return "Shown only above the band";
    if (this.kind === "faded") return "No feedback on this incision";
    return "Feedback off for this trial";
  }

  describe() {
    let text = `Feedback during this trial: ${WORDS[this.kind] || this.kind}`;
    if (this.kind === "faded" && this.share !== null) text += ` (${Math.round(this.share * 100)} % of incisions)`;
    if (this.retention) text += " · retention test";
    return `${text}.`;
  }
}
