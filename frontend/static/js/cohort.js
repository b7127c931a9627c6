// The cohort view (instructors, admins): planes with score contours, force by score,
// agreement, correlations and group tests, filtered by cohort and date.
import { api, newestOnly, requireUser, STALE } from "./api.js";
import { showProgression } from "./cohort-progression.js";
import { showSchedule } from "./cohort-schedule.js";
import { el, fill } from "./dom.js";
import { renderHeader } from "./shell.js";
import { points } from "./trial-rating.js";
import {
  emptyFigure, explainError, formatNumber, keepFiguresFitted, renderFigure, setStatus,
} from "./plots.js";

const FEATURE_NAMES = {
  abruptness: "Abruptness", smoothness: "Smoothness", energy: "Energy",
  confidence: "Confidence", amplitude: "Amplitude", consistency: "Consistency",
};
const PLANES = { "fig-velocity": "velocity_plane", "fig-pc12": "pc12_plane", "fig-pc13": "pc13_plane" };
const status = document.getElementById("report-status");
const expertSelect = document.getElementById("filter-expert");
const newestReport = newestOnly(); // a filter changed while a report computed: its answer is dropped

function query() {
  const params = new URLSearchParams();
  const cohort = document.getElementById("filter-cohort").value;
  const from = document.getElementById("filter-from").value;
  const to = document.getElementById("filter-to").value;
  if (cohort) params.set("cohort_id", cohort);
  if (from) params.set("date_from", from);
  if (to) params.set("date_to", to);
  const exclude = document.getElementById("filter-exclude");
  if (exclude.checked) params.set("exclude", exclude.value);
  return params;
}

function pValue(p) {
  if (p === null || p === undefined) return "—";
  return p < 0.001 ? "< 0.001" : formatNumber(p, 3);
}

function showExperts(experts) {
  const previous = expertSelect.value;
  fill(expertSelect, experts.length
    ? experts.map((e) => el("option", { value: e }, `expert ${e}`))
    : el("option", { value: "" }, "no ratings"));
  expertSelect.disabled = experts.length === 0;
  if (experts.includes(previous)) expertSelect.value = previous;
}

// Show only the chosen expert's contour layer on each plane (traces carry meta.expert).
function showContours() {
  const expert = expertSelect.value;
  for (const id of Object.keys(PLANES)) {
    const element = document.getElementById(id);
    if (!element.data) continue;
    const indices = [];
    const visible = [];
    element.data.forEach((trace, i) => {
      if (trace.type === "contour") {
        indices.push(i);
        visible.push(trace.meta && trace.meta.expert === expert);
      }
    });
    if (indices.length) window.Plotly.restyle(element, { visible }, indices);
  }
}

function showAgreement(agreement) {
  const hint = document.getElementById("agreement-hint");
  hint.textContent = agreement.message
    ? agreement.message
    : `Experts ${agreement.experts.join(", ")} on the ${agreement.n_trials} trials every one of them rated${
      agreement.excluded && agreement.excluded.length
        ? `, leaving out ${agreement.excluded.map(([e, s]) => `${e} on ${s}`).join(", ")}` : ""}.`;
  fill(document.querySelector("#icc-table tbody"), (agreement.icc || []).map((f) => el("tr", {},
    el("th", { scope: "row" }, f.form, " ", el("span", { class: "legend-note" }, f.description)),
    el("td", { class: "num" }, formatNumber(f.icc)),
    el("td", { class: "nowrap" }, `${formatNumber(f.ci_low)} to ${formatNumber(f.ci_high)}`),
    el("td", { class: "num" }, formatNumber(f.f_statistic)),
    el("td", { class: "num" }, pValue(f.p_value)))));
  document.getElementById("icc-table").hidden = !(agreement.icc || []).length;
}

// The active reference's evidence: per target the model's held-out error beside always guessing
// the average and the permutation p; beside it, each expert against the others (the error a
// human rater makes), so the model's error is read against the raters'.
function showEvidence(evidence) {
  const hint = document.getElementById("evidence-hint");
  const ready = evidence.state === "ready";
  const unit = evidence.unit === "subject" ? "each subject's trials held out together" : "each trial held out";
  hint.textContent = ready
    ? `On the reference “${evidence.reference_name}”: the predictor fixed in advance (${evidence.prespecified.family.replaceAll("_", " ")} on ${evidence.prespecified.features.join(" and ")}), with ${unit} (${evidence.folds} folds); p from ${evidence.permutations} shuffles of the scores, Holm-corrected across the targets. A score is shown on the reports only where p is below ${evidence.alpha}.`
    : evidence.message;
  const who = (t) => (t === "consensus" ? "consensus" : t);
  fill(document.querySelector("#evidence-table tbody"), Object.entries(evidence.targets).map(([t, r]) => el("tr", {},
    el("th", { scope: "row" }, who(t)),
    el("td", { class: "num" }, formatNumber(r.held_out_mae)),
    el("td", { class: "num" }, formatNumber(r.baseline_mae)),
    el("td", { class: "num" }, formatNumber(r.permutation_p_holm, 3)),
    el("td", {}, `${formatNumber(r.mean_width, 1)} (${formatNumber(r.constant_mean_width, 1)})`),
    el("td", {}, r.reliable
      ? el("span", { class: "badge badge-ok" }, "predicts better than the average")
      : `${r.statement.charAt(0).toUpperCase()}${r.statement.slice(1)}.`))));
  document.getElementById("evidence-table").hidden = !ready;
  const yardstick = evidence.yardstick;
  document.getElementById("yardstick-hint").textContent = !ready ? ""
    : yardstick.reason ?? `The raters' yardstick: ${yardstick.reading}.`;
  fill(document.querySelector("#yardstick-table tbody"), Object.entries(ready ? yardstick.raters : {}).map(([e, r]) => el("tr", {},
    el("th", { scope: "row" }, e),
    el("td", { class: "num" }, formatNumber(r.mae)),
    el("td", { class: "num" }, r.kappa === null ? "—" : formatNumber(r.kappa)),
    el("td", { class: "num" }, String(r.n)))));
  document.getElementById("yardstick-table").hidden = !ready || !Object.keys(yardstick.raters).length;
}

// The site's proficiency standard per feature on the active reference, and how many of the
// chosen trials meet it; where it cannot be set yet, the reason (the trial reports then show
// distances from the surgeons' mean only).
function showStandard(standard, nTrials) {
  document.getElementById("standard-hint").textContent = standard.statement;
  const rule = (e) => ("cut" in e
    ? `${e.expert_side === "above" ? "at least" : "at most"} ${formatNumber(e.cut)} (95 % interval ${formatNumber(e.low)} to ${formatNumber(e.high)})`
    : `${formatNumber(e.low)} to ${formatNumber(e.high)}`);
  fill(document.querySelector("#standard-table tbody"), Object.entries(standard.features).map(([name, e]) => el("tr", {},
    el("th", { scope: "row" }, FEATURE_NAMES[name] ?? name),
    el("td", {}, e.set ? rule(e) : `cannot be set yet: ${e.reason.split(": ").slice(-1)[0]}`),
    el("td", { class: "num" }, e.set ? `${standard.meeting[name]} of ${nTrials}` : "—"))));
}

function groupTestBlock(expert, t) {
  const title = el("h3", {}, `Expert ${expert}`);
  if (t.message) return el("div", { class: "panel" }, title, el("p", { class: "empty-state" }, t.message));
  const pairs = t.pairwise.map((p) => el("tr", {},
    el("td", { class: "nowrap" }, `${points(p.group_a)} vs ${points(p.group_b)}`),
    el("td", { class: "num" }, formatNumber(p.mean_difference, 3)),
    el("td", { class: "num" }, pValue(p.p_value)),
    el("td", {}, p.significant ? "yes" : "no")));
  return el("div", { class: "panel" }, title,
    el("p", {},
      `Levene W = ${formatNumber(t.levene_statistic, 1)}, p ${pValue(t.levene_p)}`, el("br"),
      `Welch F = ${formatNumber(t.welch_statistic, 1)}, p ${pValue(t.welch_p)}`),
    el("div", { class: "table-scroll" }, el("table", { class: "data-table compact" },
      el("caption", {}, "Games-Howell, scores compared"),
      el("thead", {}, el("tr", {},
        el("th", { scope: "col" }, "Scores"),
        el("th", { scope: "col", class: "num" }, "Mean diff. (F_ref)"),
        el("th", { scope: "col", class: "num" }, "p"),
        el("th", { scope: "col" }, "Significant"))),
      el("tbody", {}, pairs))));
}

function showGroupTests(tests) {
  const blocks = Object.entries(tests).map(([expert, t]) => groupTestBlock(expert, t));
  fill(document.getElementById("group-tests"), blocks.length ? blocks
    : el("p", { class: "empty-state" }, "No expert ratings among these trials, so there is nothing to test."));
}

function criticalValues(correlations) {
  const values = new Set();
  for (const rows of Object.values(correlations)) {
    for (const r of rows) values.add(`${formatNumber(r.critical_value)} for n = ${r.n}`);
  }
  return [...values].join("; ");
}

const LISTED = 100; // trials named on the page at most (a cohort may hold thousands)

async function load() {
  setStatus(status, "Loading the cohort…", "busy");
  let report;
  try {
    report = await newestReport(() => api(`/figures/cohort?${query()}`));
  } catch (error) {
    setStatus(status, explainError(error, "cohort view"), "error");
    document.getElementById("report-body").hidden = true;
    return;
  }
  if (report === STALE) return; // a filter changed while this report computed
  document.getElementById("report-body").hidden = false;
  const empty = report.n_trials === 0;
  document.getElementById("no-trials").hidden = !empty;
  document.getElementById("cohort-sections").hidden = empty;
  const n = report.n_trials;
  document.getElementById("report-meta").textContent =
    `${n} trial${n === 1 ? "" : "s"} · ${report.experts.length} experts · reference ${report.reference_version}`;
  showExperts(report.experts);
  const skipped = document.getElementById("skipped");
  fill(skipped, ...report.skipped.slice(0, LISTED).map((s) => el("li", {}, `Left out: ${s}`)),
    ...(report.skipped.length > LISTED ? [el("li", {}, `… and ${report.skipped.length - LISTED} more left out`)] : []));
  skipped.hidden = report.skipped.length === 0;
  if (empty) {
    setStatus(status, "");
    return;
  }
  showAgreement(report.agreement);
  showEvidence(report.evidence);
  showStandard(report.proficiency_standard, report.n_trials);
  showGroupTests(report.group_tests);
  const critical = criticalValues(report.correlations);
  document.getElementById("correlation-hint").textContent =
    `Model parameters and features against each expert's scores; * marks ρ beyond the one-tailed critical value (α = 0.05)${critical ? `: ${critical}` : ""}.`;
  const figures = report.figures;
  const missing = {
    "fig-force-score": "No expert ratings among these trials.",
    "fig-agreement": report.agreement.message || "Not enough ratings for agreement.",
    "fig-correlations": "Each expert needs four or more rated trials for correlations.",
  };
  const slots = { ...PLANES, "fig-force-score": "force_by_score", "fig-agreement": "agreement",
    "fig-correlations": "correlations" };
  await Promise.all(Object.entries(slots).map(([id, name]) => (figures[name]
    ? renderFigure(id, figures[name])
    : emptyFigure(id, missing[id] || "No data for this figure."))));
  showContours();
  document.getElementById("provenance").textContent =
    `Trials: ${report.trials.slice(0, LISTED).map((t) => t.label).join(", ")}${
      report.trials.length > LISTED ? `, … and ${report.trials.length - LISTED} more` : ""}`;
  setStatus(status, "");
}

async function main() {
  const me = await requireUser();
  renderHeader(me);
  keepFiguresFitted();
  if (!["admin", "instructor"].includes(me.role)) {
    setStatus(status, "The cohort view is for instructors and admins. Your own progress is on the My progress page.", "error");
    return;
  }
  const cohorts = await api("/cohorts");
  const select = document.getElementById("filter-cohort");
  for (const c of cohorts) select.add(new Option(c.name, c.id));
  const reference = cohorts.find((c) => c.is_reference);
  if (reference) select.value = String(reference.id);
  const schedule = document.getElementById("feedback-schedule");
  const scheduled = () => showSchedule(schedule, select.value).catch((error) => {
    fill(schedule, el("p", { class: "status error" }, explainError(error, "feedback schedule")));
    schedule.hidden = false;
  });
  select.addEventListener("change", scheduled);
  scheduled();
  const progression = document.getElementById("progression");
  const progressed = () => showProgression(progression, select.value).catch((error) => {
    fill(progression, el("p", { class: "status error" }, explainError(error, "progression")));
    progression.hidden = false;
  });
  select.addEventListener("change", progressed);
  progressed();
  document.getElementById("filter-cohort").addEventListener("change", load);
  document.getElementById("filter-from").addEventListener("change", load);
  document.getElementById("filter-to").addEventListener("change", load);
  document.getElementById("filter-exclude").addEventListener("change", load);
  expertSelect.addEventListener("change", showContours);
  await load();
}

main();
