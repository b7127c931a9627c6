// The subject report's progression: outcomes under the cohort's criterion, the sequential tests
// (LC-CUSUM for competence, the Bernoulli CUSUM for deterioration and relapse), the learning
// curve, and each retention test against the end of practice, from /progression/subjects/{id}.
import { api } from "./api.js";
import { el, fill } from "./dom.js";
import { explainError, formatNumber, renderFigure } from "./plots.js";

const FIGURES = ["cusum", "gaussian", "curve", "outcome_strip", "self_assessment"];

const at = (point) => (point ? `trial ${point.label} (judged trial ${point.number})` : null);

function sentences(report) {
  const tests = report.tests;
  if (!report.criterion) return ["This cohort has no progression criterion yet: trials are not judged."];
  if (!tests) return ["No trial of this subject has been judged by the cohort's criterion yet."];
  const lines = [
    tests.proficient
      ? `Proficient since ${at(tests.proficient_at)}: ${report.criterion.streak} successes in a row.`
      : `Not yet proficient: proficiency needs ${report.criterion.streak} successes in a row.`,
    tests.competence_at ? `The LC-CUSUM signalled competence at ${at(tests.competence_at)}.` : "The LC-CUSUM has not signalled competence.",
  ];
  if (tests.relapse_at) lines.push(`Relapse: the CUSUM restarted at proficiency signalled at ${at(tests.relapse_at)}.`);
  if (tests.stuck) lines.push(`Stuck: none of the last ${report.criterion.stuck_window} trials beat the best predicted score before them.`);
  const curve = tests.curve;
  lines.push(curve.fitted
    ? `Learning curve (${curve.family}): plateau ${formatNumber(curve.plateau)} points (95 % ${formatNumber(curve.plateau_interval[0])} to ${formatNumber(curve.plateau_interval[1])}), reached (95 % of the way) after ${formatNumber(curve.trials_to_plateau, 1)} trials (95 % ${formatNumber(curve.trials_to_plateau_interval[0], 1)} to ${formatNumber(curve.trials_to_plateau_interval[1], 1)}).`
    : `No learning curve: ${curve.reason}.`);
  return lines;
}

function retentionTable(rows) {
  return el("table", { id: "retention-table", class: "data-table compact" },
    el("thead", {}, el("tr", {}, ["Retention test", "Days after practice", "Its score", "End of practice (mean of last trials)", "Difference"].map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, rows.map((r) => el("tr", {},
      el("th", { scope: "row" }, el("a", { href: `/trial?id=${r.trial_id}` }, r.label)),
      el("td", { class: "num" }, formatNumber(r.days_after, 1)),
      el("td", { class: "num" }, `${formatNumber(r.score)}${r.success === null ? "" : r.success ? " (success)" : " (failure)"}`),
      el("td", { class: "num" }, `${formatNumber(r.end_of_practice.mean_score)} (${r.end_of_practice.successes} of ${r.end_of_practice.n} successes)`),
      el("td", { class: "num" }, formatNumber(r.difference))))));
}

// Fill the progression section of the subject report for subject `id`.
export async function showProgression(id) {
  const section = document.getElementById("progression");
  let report;
  try {
    report = await api(`/progression/subjects/${id}`);
  } catch (error) {
    fill(document.getElementById("progression-reading"), el("li", { class: "error" }, explainError(error, "progression")));
    section.hidden = false;
    return;
  }
  fill(document.getElementById("progression-reading"), sentences(report).map((s) => el("li", {}, s)));
  const alerts = report.tests?.alerts ?? [];
  const list = document.getElementById("progression-alerts");
  fill(list, alerts.map((a) => el("li", { "data-kind": a.kind }, a.message)));
  list.hidden = alerts.length === 0;
  const recorded = document.getElementById("progression-events");
  fill(recorded, report.events.map((e) => el("li", { "data-kind": e.kind },
    `${e.kind === "proficient" ? "Reached proficiency" : "Relapsed"} at judged trial ${e.number} under criterion version ${e.criterion_version}`
    + `${e.cause === "criterion" ? " (recorded as that version was set)" : ""}, recorded ${new Date(e.recorded_at).toLocaleString()}.`)));
  recorded.hidden = report.events.length === 0;
  const retention = document.getElementById("retention");
  fill(retention, report.retention.length
    ? retentionTable(report.retention)
    : el("p", { class: "hint" }, "No retention test yet."));
  section.hidden = false;
  for (const name of FIGURES) await renderFigure(`fig-progress-${name.replaceAll("_", "-")}`, report.figures[name]);
}
