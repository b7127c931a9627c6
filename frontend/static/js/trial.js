// The trial report: figures from /figures/trials/{id}, ratings (and the caller's own, as their
// linked expert), downloads, print.
import { api, requireUser } from "./api.js";
import { el, fill } from "./dom.js";
import { runJob } from "./jobs.js";
import { FeedbackSchedule } from "./live-schedule.js";
import { showTrialRecording } from "./recordings.js";
import { renderHeader } from "./shell.js";
import { showGoal } from "./trial-goal.js";
import { ratingText, setupMyRating } from "./trial-rating.js";
import { showTrialVideo } from "./trial-video.js";
import {
  emptyFigure, explainError, formatNumber, keepFiguresFitted, queryId, renderFigure, setStatus,
} from "./plots.js";

const FEATURES = {
  abruptness: "Abruptness", smoothness: "Smoothness", energy: "Energy",
  confidence: "Confidence", amplitude: "Amplitude", consistency: "Consistency",
};
const METHODS = {
  nearest_neighbour: "nearest neighbour", linear_interpolation: "linear interpolation",
  k_nearest_neighbours: "3 nearest neighbours", ridge: "ridge regression",
};
const status = document.getElementById("report-status");

function fillList(id, items) {
  const list = document.getElementById(id);
  fill(list, items.map((s) => el("li", {}, s)));
  list.hidden = items.length === 0;
}

// Coloured toward / away from the surgeons only where every surgeon trial lies on one side; a
// value past their range on their side says so (it is not inside the range the pages count).
function percentileCell(p) {
  const text = `P${formatNumber(p.percentile, 0)}`;
  if (p.toward_surgeons === null || p.toward_surgeons === undefined) return text;
  const where = !p.toward_surgeons ? "away from the surgeons"
    : p.within_surgeon_range ? "toward the surgeons" : "past the surgeons, on their side";
  return el("span", { class: p.toward_surgeons ? "badge badge-ok" : "badge badge-warn" },
    `${text} (${where})`);
}

// The site's proficiency standard for one feature: met or not (with the cut or interval), or,
// where it cannot be set yet, the distance from the surgeons' mean only.
function standardCell(standard, name) {
  const entry = standard.features[name];
  const verdict = standard.judged.find((j) => j.name === name);
  if (!entry || !entry.set) {
    return verdict && verdict.distance !== null
      ? `distance from the surgeons' mean: ${verdict.distance >= 0 ? "+" : ""}${formatNumber(verdict.distance)}`
      : "—";
  }
  const rule = "cut" in entry
    ? `${entry.expert_side === "above" ? "at least" : "at most"} ${formatNumber(entry.cut)} (95 % interval ${formatNumber(entry.low)} to ${formatNumber(entry.high)})`
    : `${formatNumber(entry.low)} to ${formatNumber(entry.high)}`;
  return el("span", { class: verdict.meets ? "badge badge-ok" : "badge badge-warn" },
    `${verdict.meets ? "meets" : "does not meet"} ${rule}`);
}

// The one definition of the surgeons' range (the same on every page) and what it supports, and
// the site's proficiency standard the features table judges the trial by.
function showSurgeonRange(report) {
  const range = Object.values(report.surgeon_ranges)[0];
  const note = document.getElementById("surgeon-range-note");
  note.hidden = range === undefined;
  if (range) note.textContent = range.statement;
  const standard = document.getElementById("standard-note");
  standard.textContent = report.proficiency_standard.statement;
  standard.hidden = false;
}

// The consensus prediction with its interval as the one headline, or why there is none; each
// expert's own answer stays folded below with why they are not the headline.
function showPredictionHeadline(report) {
  const headline = report.prediction_headline;
  document.getElementById("prediction-headline-sentence").textContent = headline.sentence;
  document.getElementById("prediction-headline-detail").textContent =
    headline.shown ? headline.basis : `Why: ${headline.reason}.`;
  document.getElementById("expert-answers-note").textContent = report.expert_answers_note;
  const folded = document.getElementById("expert-predictions");
  folded.addEventListener("toggle", () => {
    const figure = document.getElementById("fig-predictions");
    if (folded.open && figure.dataset.rendered) window.Plotly.Plots.resize(figure);
  });
}

// One row per expert and the consensus, as the reference's evidence allows: a reliable target
// (Holm-corrected p below 0.05) gets its score with its interval beside the average's; any
// other gets the plain-words sentence, never a number.
function fillPredictions(evidence) {
  const spec = evidence.prespecified;
  const predictor = spec ? `${METHODS[spec.family] ?? spec.family} on ${spec.features.join(" × ")}` : "";
  const interval = (low, high) => `${formatNumber(low, 1)} to ${formatNumber(high, 1)}`;
  fill(document.querySelector("#predictions-table tbody"), Object.entries(evidence.targets).map(
    ([target, a]) => el("tr", {},
      el("th", { scope: "row" }, target === "consensus" ? "consensus" : target),
      el("td", {}, predictor),
      el("td", {}, a.reliable
        ? `${formatNumber(a.score, 1)} (${formatNumber(100 * a.level, 0)} % ${a.interval_method} interval ${interval(a.low, a.high)})`
        : a.statement),
      el("td", {}, interval(a.constant_low, a.constant_high)),
      el("td", {}, `${formatNumber(a.permutation_p_holm, 3)} (uncorrected ${formatNumber(a.permutation_p, 3)})`),
      el("td", {}, `${formatNumber(a.held_out_mae)} (guessing the average: ${formatNumber(a.baseline_mae)})`),
      el("td", {}, a.outside.length
        ? el("span", { class: "badge badge-warn" }, `outside the reference on ${a.outside.map((m) => m.name).join(", ")}`)
        : a.reliable ? null : el("span", { class: "badge badge-warn" }, "not reliable")))));
}

function fillTables(report) {
  fill(document.querySelector("#features-table tbody"), report.positions.map((p) => el("tr", {},
    el("th", { scope: "row" }, FEATURES[p.name] ?? p.name,
      p.meaning ? el("div", { class: "hint" }, `higher: ${p.meaning}`) : null),
    el("td", {}, formatNumber(p.value)),
    el("td", {}, percentileCell(p)),
    el("td", {}, p.surgeon_min === null ? "—" : `${formatNumber(p.surgeon_min)} to ${formatNumber(p.surgeon_max)}`),
    el("td", {}, standardCell(report.proficiency_standard, p.name)))));
  fillPredictions(report.predictions);
  fill(document.querySelector("#metrics-table tbody"), report.metrics.map((m) => el("tr", {},
    el("th", { scope: "row" }, m.label), el("td", {}, formatNumber(m.value, 3)), el("td", {}, m.unit))));
}

async function showRatings(trialId) {
  const [ratings, experts] = await Promise.all([
    api(`/ratings?trial_id=${trialId}`), api("/experts"),
  ]);
  const names = Object.fromEntries(experts.map((e) => [e.id, e.name]));
  const scales = Object.fromEntries(experts.map((e) => [e.id, e.scale_max]));
  const rated = ratings.filter((r) => r.score !== null || r.comment);
  document.getElementById("ratings-empty").hidden = rated.length > 0;
  fill(document.getElementById("ratings"), rated.map((r) => el("li", {},
    el("div", { class: "rating-head" },
      el("strong", {}, names[r.expert_id] ?? `expert ${r.expert_id}`), " ",
      el("span", { class: "score" }, ratingText(r, scales[r.expert_id]))),
    r.comment ? el("blockquote", {}, r.comment) : null)));
}

function showHeader(trial, report) {
  document.title = `Trial ${trial.label} · forceskill`;
  document.getElementById("report-title").textContent = `Trial ${trial.label}`;
  const when = trial.performed_on ?? `date not recorded (added ${trial.created_at.slice(0, 10)})`;
  const units = report.calibrated ? "calibrated, newtons" : "normalised forces only";
  document.getElementById("report-meta").textContent =
    `Subject ${trial.subject_code} · attempt ${trial.attempt} · ${when} · ${trial.incision_count} incisions · ${units}`;
  const subject = document.getElementById("subject-link");
  subject.href = `/subject?id=${trial.subject_id}`;
  subject.textContent = `Subject ${trial.subject_code}`;
  document.getElementById("download-csv").href = `/api/v1/trials/${trial.id}/export?format=csv`;
  document.getElementById("download-csv").download = `trial-${trial.label}.csv`;
  document.getElementById("download-json").href = `/api/v1/trials/${trial.id}/export?format=json`;
  document.getElementById("download-json").download = `trial-${trial.label}.json`;
  document.getElementById("report-actions").hidden = false;
  const note = document.getElementById("calibration-note");
  if (!report.calibrated) {
    note.textContent = "This trial is not calibrated: forces are shown normalised to the trial's reference force, so there are no figures in newtons.";
    note.hidden = false;
  }
  const reference = report.reference_name === report.reference_version
    ? report.reference_version
    : `“${report.reference_name}” (${report.reference_version})`;
  document.getElementById("provenance").textContent =
    `Reference ${reference} · fitted forces in ${report.unit === "newton" ? "newtons" : "normalised units"}`;
}

// The feedback schedule the trial was recorded under (stored with it when it was created).
async function showSchedule(id) {
  const stored = await api(`/progression/trials/${id}/schedule`);
  const note = document.getElementById("feedback-note");
  const text = new FeedbackSchedule(stored).describe();
  note.textContent = stored.recorded ? text : `${text.slice(0, -1)} (recorded before schedules were stored).`;
  note.hidden = false;
}

// The trial's report; a trial never analysed is fitted first, as a job whose progress the status
// line shows. One analysed on an earlier reference moves only through the admin's re-analysis
// batch: the status line says so and there is no report (null).
async function reportOf(id) {
  const fit = await api(`/trials/${id}/fit-state`);
  if (fit.state === "analysed_on_other") {
    const earlier = fit.analysed_on.name || fit.analysed_on.version;
    const active = fit.reference_name || fit.reference_version;
    setStatus(status, `This trial was analysed on the reference “${earlier}”, not on the active reference “${active}”. An admin re-analyses trials against the active reference (Admin, Reference versions).`);
    return null;
  }
  if (fit.state === "not_fitted") {
    await runJob(`/trials/${id}/fit`, undefined, status, "Fitting the force model");
  }
  return api(`/figures/trials/${id}`);
}

async function main() {
  const me = await requireUser();
  renderHeader(me);
  keepFiguresFitted();
  document.getElementById("print-report").addEventListener("click", () => window.print());
  const id = queryId();
  if (id === null) {
    setStatus(status, "No trial chosen: open a trial from the trials list.", "error");
    return;
  }
  let trial, report;
  try {
    trial = await api(`/trials/${id}`);
    if (trial.status === "recording") showTrialRecording(document.getElementById("recording-panel"), trial.id);
    if (trial.incision_count === 0) {
      document.getElementById("report-title").textContent = `Trial ${trial.label}`;
      setStatus(status, "This trial has no incisions yet: its report appears once incisions are recorded.");
      return;
    }
    report = await reportOf(id);
    if (report === null) return;
  } catch (error) {
    setStatus(status, explainError(error, "trial report"), "error");
    return;
  }
  showHeader(trial, report);
  showSchedule(id).catch((error) => {
    const note = document.getElementById("feedback-note");
    note.textContent = explainError(error, "feedback schedule");
    note.hidden = false;
  });
  document.getElementById("report-body").hidden = false;
  showGoal(trial, me).catch((error) => {
    document.getElementById("goal-text").textContent = explainError(error, "goal");
    document.getElementById("goal-panel").hidden = false;
  });
  fillList("reading", report.reading);
  fillList("fit-messages", report.messages);
  fillTables(report);
  showSurgeonRange(report);
  showPredictionHeadline(report);
  // The ratings are asked for now, while the figures are drawn, not after them.
  const ratingsShown = showRatings(id).then(() => null, (error) => error);
  const figures = report.figures;
  const videoShown = showTrialVideo(trial).catch((error) => {
    document.getElementById("video-sync").textContent = explainError(error, "video");
  });
  await Promise.all([
    videoShown,
    renderFigure("fig-force-newton", figures.force_newton),
    renderFigure("fig-force-normalised", figures.force_normalised),
    renderFigure("fig-virtual", figures.virtual_motion),
    renderFigure("fig-model", figures.model),
    renderFigure("fig-synthetic", figures.synthetic),
    renderFigure("fig-features", figures.features),
    figures.predictions
      ? renderFigure("fig-predictions", figures.predictions)
      : emptyFigure("fig-predictions", report.predictions.message
        ?? "No predictions: the reference has no rated trials."),
  ]);
  setStatus(status, "");
  try {
    const failed = await ratingsShown;
    if (failed) throw failed;
    await setupMyRating(id, me.role, () => showRatings(id));
  } catch (error) {
    document.getElementById("ratings-empty").textContent = explainError(error, "ratings");
    document.getElementById("ratings-empty").hidden = false;
  }
}

main();
