// The subject report: learning curves from /figures/subjects/{id}, first against latest trial.
// Trainees opening /subject without an id see their own subject.
import { api, requireUser } from "./api.js";
import { el, fill } from "./dom.js";
import { renderHeader } from "./shell.js";
import { showGovernance } from "./subject-governance.js";
import { showProgression } from "./subject-progression.js";
import {
  emptyFigure, explainError, formatNumber, keepFiguresFitted, queryId, renderFigure, setStatus,
} from "./plots.js";

const FEATURES = ["abruptness", "smoothness", "energy", "confidence", "amplitude", "consistency"];
const status = document.getElementById("report-status");

// Why a target's score is not drawn, in plain words: the evidence is still being computed, or
// force does not predict that expert's scores better than their average (with its p).
function showScoreStatements(report) {
  const evidence = report.score_evidence;
  const lines = evidence.state === "ready" ? Object.values(evidence.statements) : [evidence.message];
  const list = document.getElementById("score-statements");
  fill(list, lines.map((line) => el("li", {}, line)));
  list.hidden = lines.length === 0;
}

function fillTrials(report) {
  fill(document.querySelector("#subject-trials tbody"), report.trials.map((t) => el("tr", {},
    el("th", { scope: "row" }, el("a", { href: `/trial?id=${t.trial_id}` }, t.label)),
    el("td", {}, String(t.attempt)), el("td", {}, t.performed_on ?? `not recorded (added ${t.created_at.slice(0, 10)})`),
    el("td", {}, t.calibrated ? "newtons" : "normalised"),
    FEATURES.map((f) => el("td", { class: "num" }, formatNumber(t.features[f]))))));
}

async function main() {
  const me = await requireUser();
  renderHeader(me);
  keepFiguresFitted();
  document.getElementById("print-report").addEventListener("click", () => window.print());
  const id = queryId() ?? (me.role === "trainee" ? me.subject_id : null);
  if (id === null || id === undefined) {
    const message = me.role === "trainee"
      ? "Your account is not linked to a subject yet; ask your instructor to link it."
      : "No subject chosen: open a trial from the trials list and follow its subject link.";
    setStatus(status, message, "error");
    return;
  }
  showGovernance(me, id);
  let report;
  try {
    report = await api(`/figures/subjects/${id}`);
  } catch (error) {
    setStatus(status, explainError(error, "subject report"), "error");
    return;
  }
  document.title = `Subject ${report.code} · forceskill`;
  document.getElementById("report-title").textContent = `Subject ${report.code}`;
  const n = report.trials.length;
  const reference = report.reference_name === report.reference_version
    ? report.reference_version
    : `“${report.reference_name}” (${report.reference_version})`;
  document.getElementById("report-meta").textContent =
    `${report.role} · ${n} analysed trial${n === 1 ? "" : "s"} · reference ${reference}`;
  document.getElementById("report-actions").hidden = false;
  document.getElementById("report-body").hidden = false;
  const skipped = document.getElementById("skipped");
  fill(skipped, report.skipped.map((s) => el("li", {}, `Not analysed: ${s}`)));
  skipped.hidden = report.skipped.length === 0;
  if (n === 0) {
    document.getElementById("no-trials").hidden = false;
    document.getElementById("trial-sections").hidden = true;
    setStatus(status, "");
    return;
  }
  fillTrials(report);
  showScoreStatements(report);
  const range = Object.values(report.feature_benchmarks)[0];
  const note = document.getElementById("surgeon-range-note");
  note.hidden = range === undefined;
  if (range) note.textContent = range.statement;
  fill(document.getElementById("proficiency"), Object.values(report.proficiency ?? {}).map((p) =>
    el("li", { class: p.proficient ? "proficient" : null }, p.sentence)));
  const figures = report.figures;
  await Promise.all([
    renderFigure("fig-feature-curve", figures.feature_curve),
    figures.score_curve
      ? renderFigure("fig-score-curve", figures.score_curve)
      : emptyFigure("fig-score-curve", "No predicted score is drawn: see above why."),
    renderFigure("fig-first-latest-profiles", figures.first_latest_profiles),
    renderFigure("fig-first-latest-features", figures.first_latest_features),
  ]);
  await showProgression(id);
  setStatus(status, "");
}

main();
