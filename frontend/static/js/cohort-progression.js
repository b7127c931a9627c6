// The cohort's progression criterion, set by its instructors and admins, and the progression
// table it gives (proficient, trials to proficiency, stuck, relapsed) with the alerts. Setting a
// criterion adds a version: outcomes already stored keep the version that judged them.
import { api, ApiError } from "./api.js";
import { el, fill } from "./dom.js";
import { renderFigure } from "./plots.js";

const FEATURES = ["abruptness", "smoothness", "energy", "confidence", "amplitude", "consistency"];

function explain(error) {
  return error instanceof ApiError ? error.message : "the server cannot be reached";
}

const number = (id, value, attrs) => el("input", { id, type: "number", value: value === null || value === undefined ? "" : String(value), ...attrs });
const yesNo = (value) => (value ? "yes" : "no");

function describe(criterion) {
  if (!criterion) return "No criterion yet: trials are not judged, and nobody can be proficient.";
  const rule = criterion.rule;
  const parts = [];
  if (rule.score) parts.push(`predicted consensus score${rule.score.lower_bound ? " (its interval's lower bound)" : ""} at least ${rule.score.threshold}`);
  if (rule.features) parts.push(`${rule.features.standards.map((s) => s.name).join(", ")} meeting the site's standard (${rule.features.method.replace("_", " ")})`);
  if (rule.campaign) parts.push(`a consensus rating of at least ${rule.campaign.threshold} in campaign "${rule.campaign.name}" (once its ${rule.campaign.ratings_per_trial} ratings per trial are in)`);
  const limits = criterion.limits;
  return `Version ${criterion.version}: a trial succeeds with ${parts.join(rule.combine === "all" ? " and " : " or ")}; proficient after ${criterion.streak} in a row. `
    + `CUSUM p0 = ${criterion.acceptable}, p1 = ${criterion.unacceptable}, h = ${limits.cusum.limit.toFixed(2)} (LC-CUSUM h = ${limits.lc_cusum.limit.toFixed(2)}, ${limits.cusum.method}); stuck after ${criterion.stuck_window} trials without a new best.`;
}

function criterionForm(cohortId, read, say, reload) {
  const current = read.current;
  const rule = current?.rule ?? {};
  const threshold = number("criterion-threshold", rule.score?.threshold ?? 2, { min: "0", max: "3", step: "0.05" });
  const lower = el("input", { id: "criterion-lower", type: "checkbox", checked: Boolean(rule.score?.lower_bound) });
  const chosen = new Set((rule.features?.standards ?? []).map((s) => s.name));
  const usable = read.features.usable;
  const boxes = FEATURES.map((name) => el("input", { type: "checkbox", value: name, id: `criterion-feature-${name}`, disabled: !usable, checked: chosen.has(name) }));
  const method = el("select", { id: "criterion-method", disabled: !usable },
    el("option", { value: "tolerance_interval" }, "Tolerance interval of the experts"),
    el("option", { value: "contrasting_groups", disabled: !read.features.contrasting_groups }, "Contrasting groups"));
  const campaign = el("select", { id: "criterion-campaign", disabled: read.campaigns.length === 0 },
    el("option", { value: "" }, "no campaign"),
    read.campaigns.map((c) => el("option", { value: String(c.id) }, `${c.name} (${c.state}, ${c.ratings_per_trial} ratings per trial, ${c.n_items} trials)`)));
  campaign.value = rule.campaign ? String(rule.campaign.campaign_id) : "";
  const consensus = number("criterion-consensus", rule.campaign?.threshold ?? 2, { min: "0", max: "3", step: "0.05" });
  const combine = el("select", { id: "criterion-combine" }, el("option", { value: "all" }, "all parts"), el("option", { value: "any" }, "any part"));
  combine.value = rule.combine ?? "all";
  const streak = number("criterion-streak", current?.streak ?? 2, { min: "1", max: "20", step: "1" });
  const p0 = number("criterion-p0", current?.acceptable ?? 0.1, { min: "0.01", max: "0.98", step: "0.01" });
  const p1 = number("criterion-p1", current?.unacceptable ?? 0.3, { min: "0.02", max: "0.99", step: "0.01" });
  const alpha = number("criterion-alpha", current?.limits.cusum.alpha ?? 0.05, { min: "0.001", max: "0.5", step: "0.001" });
  const horizon = number("criterion-horizon", current?.limits.cusum.horizon ?? 30, { min: "1", max: "200", step: "1" });
  const stuck = number("criterion-stuck", current?.stuck_window ?? 5, { min: "2", max: "50", step: "1" });
  const form = el("form", { id: "criterion-form", class: "filters", "aria-label": "Progression criterion", "data-cohort": String(cohortId) },
    el("label", { for: "criterion-threshold" }, "Predicted score at least (0-3)"), threshold,
    el("label", { for: "criterion-lower" }, lower, " judge the interval's lower bound"),
    el("fieldset", {}, el("legend", {}, "Features meeting the site's standard"),
      FEATURES.map((name, i) => el("label", { for: `criterion-feature-${name}` }, boxes[i], ` ${name}`)),
      el("label", { for: "criterion-method" }, "Standard"), method),
    el("fieldset", {}, el("legend", {}, "A campaign's consensus rating"),
      el("label", { for: "criterion-campaign" }, "Campaign"), campaign,
      el("label", { for: "criterion-consensus" }, "Consensus at least (0-3)"), consensus),
    el("label", { for: "criterion-combine" }, "A success needs"), combine,
    el("label", { for: "criterion-streak" }, "Successes in a row for proficiency"), streak,
    el("label", { for: "criterion-p0" }, "Acceptable failure rate p0"), p0,
    el("label", { for: "criterion-p1" }, "Unacceptable failure rate p1"), p1,
    el("label", { for: "criterion-alpha" }, "False-signal probability α"), alpha,
    el("label", { for: "criterion-horizon" }, "over (trials)"), horizon,
    el("label", { for: "criterion-stuck" }, "Stuck after (trials without a new best)"), stuck,
    el("button", { type: "submit", class: "primary" }, "Save criterion"));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const names = boxes.filter((b) => b.checked).map((b) => b.value);
    const body = {
      score: threshold.value === "" ? null : { threshold: Number(threshold.value), lower_bound: lower.checked },
      features: names.length ? { names, method: method.value } : null,
      campaign: campaign.value ? { campaign_id: Number(campaign.value), threshold: Number(consensus.value) } : null,
      combine: combine.value,
      streak: Number(streak.value),
      acceptable: Number(p0.value),
      unacceptable: Number(p1.value),
      alpha: Number(alpha.value),
      horizon: Number(horizon.value),
      stuck_window: Number(stuck.value),
    };
    try {
      const saved = await api(`/progression/cohorts/${cohortId}/criterion`, { method: "PUT", body });
      const text = `Saved as version ${saved.version}: trials fitted from now on are judged by it; earlier outcomes keep theirs.`;
      say(text);
      await reload(text); // the section is drawn anew: the new status keeps the message
    } catch (error) {
      say(`Not saved: ${explain(error)}.`, true);
    }
  });
  return form;
}

function table(progress) {
  return el("table", { id: "progression-table", class: "data-table compact" },
    el("thead", {}, el("tr", {}, ["Subject", "Judged trials", "Proficient", "Trials to proficiency", "Stuck", "Relapsed"].map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, progress.subjects.map((s) => el("tr", { "data-subject": String(s.subject_id) },
      el("th", { scope: "row" }, el("a", { href: `/subject?id=${s.subject_id}` }, s.code)),
      el("td", { class: "num" }, String(s.judged)),
      el("td", { class: "proficient" }, yesNo(s.proficient)),
      el("td", { class: "num" }, s.trials_to_proficiency === null ? "—" : String(s.trials_to_proficiency)),
      el("td", { class: "stuck" }, yesNo(s.stuck)),
      el("td", { class: "relapsed" }, yesNo(s.relapsed))))));
}

let latest = 0; // the newest call: an older one that answers late shows nothing

// Fill `container` with the criterion (a form for those who manage the cohort) and the table;
// `notice` is said in the new section's status (what a save reported before the redraw).
export async function showProgression(container, cohortId, notice = "") {
  latest += 1;
  const mine = latest;
  if (!cohortId) {
    fill(container);
    container.hidden = true;
    return;
  }
  const status = el("p", { id: "criterion-status", class: "status", role: "status" });
  const say = (text, bad = false) => {
    status.textContent = text;
    status.classList.toggle("error", bad);
  };
  const [read, progress] = await Promise.all([
    api(`/progression/cohorts/${cohortId}/criterion`),
    api(`/progression/cohorts/${cohortId}`),
  ]);
  if (mine !== latest) return;
  if (notice) say(notice);
  const reload = (text) => showProgression(container, cohortId, text);
  const figure = progress.figures.trials_to_proficiency;
  const events = progress.events.map((e) => el("li", { "data-kind": e.kind, "data-event": String(e.id) },
    el("a", { href: `/subject?id=${e.subject_id}` }, e.code),
    ` ${e.kind === "proficient" ? "reached proficiency" : "relapsed"} at judged trial ${e.number} under version ${e.criterion_version}`,
    e.cause === "criterion" ? " (recorded as that version was set)" : "",
    `, recorded ${new Date(e.recorded_at).toLocaleString()}`));
  const alerts = progress.alerts.map((a) => el("li", { class: `alert ${a.kind}`, "data-kind": a.kind }, el("a", { href: `/subject?id=${a.subject_id}` }, a.message)));
  fill(container,
    el("h2", {}, "Progression"),
    el("p", { id: "criterion-summary", class: "hint" }, describe(read.current)),
    read.features.reason ? el("p", { id: "criterion-features-note", class: "notice" }, read.features.reason) : null,
    el("p", { id: "criterion-campaign-note", class: "hint" }, read.campaigns.length
      ? "A trial in the chosen campaign waits for its consensus (the raters' mean, on 0-3) and is judged when its last rating arrives; a trial outside it does not meet that part."
      : "No campaign you manage: a campaign's consensus rating can be a criterion part once you manage one."),
    criterionForm(cohortId, read, say, reload), status,
    el("h3", {}, "Alerts"),
    alerts.length ? el("ul", { id: "progression-alerts", class: "warnings" }, alerts) : el("p", { id: "progression-alerts", class: "hint" }, "No alerts."),
    el("h3", {}, "Recorded"),
    events.length ? el("ul", { id: "progression-events" }, events) : el("p", { id: "progression-events", class: "hint" }, "Nobody has reached proficiency or relapsed yet."),
    el("h3", {}, "Subjects"),
    el("p", { class: "hint" }, `${progress.proficient} proficient (median ${progress.median_trials_to_proficiency ?? "—"} judged trials), ${progress.stuck} stuck, ${progress.relapsed} relapsed.`),
    el("div", { class: "table-scroll" }, table(progress)),
    figure ? el("div", { id: "fig-trials-to-proficiency", class: "figure loading", role: "img", "aria-label": "Trials to proficiency per subject" }) : null);
  container.hidden = false;
  if (figure) await renderFigure("fig-trials-to-proficiency", figure);
}
