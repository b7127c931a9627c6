// The instructor's campaigns page: make a campaign (form, a cohort's trials, raters, ratings per
// trial, deadline), follow one (each rater's progress, reliability recomputed every few seconds
// while it is open), close it and export its ratings.
import { api, apiAll, ApiError, newestOnly, requireUser, STALE } from "./api.js";
import { el, fill } from "./dom.js";
import { formatNumber, queryId, setStatus } from "./plots.js";
import { renderHeader } from "./shell.js";

const $ = (id) => document.getElementById(id);
const REFRESH_MS = 4000;
const latest = newestOnly();

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function interval(estimate) {
  if (!estimate || estimate.low === null || estimate.high === null) return "—";
  return `${formatNumber(estimate.low)} to ${formatNumber(estimate.high)}`;
}

// ---- one campaign -----------------------------------------------------------------------

function coefficientRow(row) {
  const single = row.icc ? row.icc.single : null;
  const average = row.icc ? row.icc.average : null;
  const iccName = single ? single.method.replace(/ \(.*\)$/, "") : (row.icc_reason || "—");
  const cells = [
    el("td", {}, row.label),
    el("td", {}, iccName, average ? ` · ${average.method.replace(/ \(.*\)$/, "")} ${formatNumber(average.value)}` : null),
    el("td", { class: "num" }, single ? formatNumber(single.value) : "—"),
    el("td", {}, interval(single)),
    el("td", { class: "num", title: row.alpha_reason || null }, row.alpha ? formatNumber(row.alpha.value) : "—"),
    el("td", {}, interval(row.alpha)),
    el("td", { class: "num" }, single ? String(single.n_items) : (row.alpha ? String(row.alpha.n_items) : "0")),
  ];
  return el("tr", { "data-key": row.key }, cells);
}

function modelSentence(model) {
  if (!model.result) return model.reason;
  const r = model.result;
  const rho = r.spearman
    ? `Spearman's rho ${formatNumber(r.spearman.value)} (${interval(r.spearman)})`
    : "Spearman's rho undefined (no variation)";
  const verdict = r.beats_baseline ? "better than" : "no better than";
  return `On ${r.n_items} items with a held-out prediction (scale ${model.scale}): MAE `
    + `${formatNumber(r.mae)} against ${formatNumber(r.baseline_mae)} for a constant, `
    + `${verdict} the constant; ${rho}.`;
}

function renderReliability(result) {
  // the date as well as the time: a page left open overnight must not pass yesterday's figures
  // off as today's
  const when = new Date(result.computed_at).toLocaleString(undefined, { dateStyle: "medium", timeStyle: "medium" });
  $("reliability-when").textContent = `· ${result.n_final} final ratings, computed ${when}`;
  $("reliability-when").dataset.nFinal = String(result.n_final);
  $("reliability-design").textContent = result.design === "crossed"
    ? "Fully crossed (every rater rates every trial): ICC(2,1) and ICC(2,k), two-way random, absolute agreement."
    : "Raters differ by trial: ICC(1,1), one-way random, on the trials with all their ratings.";
  fill($("reliability-table").tBodies[0], [...result.items, result.total].map(coefficientRow));
  fill($("bias-table").tBodies[0], result.raters.map((b) => el("tr", {},
    el("td", {}, b.display_name),
    el("td", { class: "num" }, formatNumber(b.bias)),
    el("td", {}, interval(b)),
    el("td", { class: "num" }, String(b.n_items)),
    el("td", { class: b.flagged ? "flagged" : null }, b.flagged ? "outside 0" : "—"))));
  $("model-line").textContent = modelSentence(result.model);
}

function renderCampaign(campaign) {
  $("detail-title").textContent = campaign.name;
  const manager = campaign.manager;
  const deadline = campaign.deadline ? ` · deadline ${new Date(campaign.deadline).toLocaleString()}` : "";
  $("detail-meta").textContent = `${campaign.form.name} v${campaign.form.version} · ${campaign.n_items} trials · `
    + `${campaign.ratings_per_trial} ratings per trial · ${campaign.state}${deadline} · `
    + `${manager.ratings_final} of ${manager.ratings_needed} ratings final · seed ${manager.seed}`;
  fill($("progress-table").tBodies[0], manager.raters.map((r) => el("tr", {},
    el("td", {}, r.display_name), el("td", { class: "num" }, String(r.done)),
    el("td", { class: "num" }, String(r.total)))));
  $("detail-export").setAttribute("href", `/api/v1/campaigns/${campaign.id}/export`);
  $("detail-close").hidden = campaign.state !== "open";
  $("campaign-detail").hidden = false;
}

async function refresh(id) {
  const answer = await latest(() => Promise.all([
    api(`/campaigns/${id}`), api(`/campaigns/${id}/reliability`)]));
  if (answer === STALE) return null;
  const [campaign, result] = answer;
  renderCampaign(campaign);
  renderReliability(result);
  return campaign;
}

async function follow(id) {
  let campaign = null;
  let again = true;
  try {
    campaign = await refresh(id);
    again = !campaign || campaign.state === "open";
  } catch (error) {
    setStatus($("detail-feedback"), message(error), "error");
    again = !(error instanceof ApiError && error.status < 500); // refused: asking again is no use
  }
  if (again) setTimeout(() => follow(id), REFRESH_MS);
}

// ---- the list and the new-campaign form -------------------------------------------------

async function listCampaigns() {
  const managed = (await api("/campaigns")).filter((c) => c.manages);
  fill($("campaign-list"), managed.length ? managed.map((c) => el("li", {},
    el("a", { href: `/campaigns?id=${c.id}` }, c.name), " ",
    el("span", { class: "hint" }, `${c.form} · ${c.n_items} trials · ${c.state}`)))
    : el("li", { class: "empty" }, "No campaigns yet."));
  $("campaign-list-section").hidden = false;
}

function checkbox(name, value, label, checked = true) {
  return el("label", {}, el("input", { type: "checkbox", name, value, checked }), " ", label);
}

async function loadTrials() {
  const cohort = $("new-cohort").value;
  const from = $("new-from").value;
  const to = $("new-to").value;
  const query = new URLSearchParams({ cohort_id: cohort });
  if (from) query.set("date_from", from);
  if (to) query.set("date_to", to);
  const answer = await latest(() => apiAll(`/trials?${query}`));
  if (answer === STALE) return;
  const rated = answer.filter((t) => t.status !== "recording" && t.incision_count > 0);
  fill($("new-trials"), el("legend", {}, `Trials (${rated.length})`),
    rated.map((t) => checkbox("trial", t.id, `${t.subject_code} ${t.label}`)));
}

async function setUpForm() {
  const [forms, cohorts, raters] = await Promise.all([
    api("/campaigns/forms"), api("/cohorts"), api("/campaigns/raters")]);
  fill($("new-form-key"), forms.map((f) => el("option", { value: f.key }, `${f.name} (v${f.version})`)));
  fill($("new-cohort"), cohorts.map((c) => el("option", { value: c.id }, c.name)));
  fill($("new-raters"), el("legend", {}, "Raters"),
    raters.map((r) => checkbox("rater", r.id, `${r.display_name} (${r.role})`, false)));
  for (const id of ["new-cohort", "new-from", "new-to"]) $(id).addEventListener("change", loadTrials);
  await loadTrials();
  $("new-form").addEventListener("submit", async (event) => {
    event.preventDefault();
    const ids = (name) => [...document.querySelectorAll(`input[name=${name}]:checked`)].map((i) => Number(i.value));
    const deadline = $("new-deadline").value;
    const body = {
      name: $("new-name").value,
      form: $("new-form-key").value,
      trial_ids: ids("trial"),
      rater_ids: ids("rater"),
      ratings_per_trial: Number($("new-per-trial").value),
      deadline: deadline ? `${deadline}T23:59:59Z` : null,
    };
    try {
      const made = await api("/campaigns", { method: "POST", body });
      location.assign(`/campaigns?id=${made.id}`);
    } catch (error) {
      setStatus($("new-error"), message(error), "error");
    }
  });
  $("campaign-new").hidden = false;
}

// Closing asks first: it ends the ratings and judges the trials waiting for the consensus.
function setUpClosing(id) {
  const ask = (open) => {
    $("close-confirm").hidden = !open;
    $("detail-close").disabled = open;
    if (open) $("close-cancel").focus();
  };
  $("detail-close").addEventListener("click", () => ask(true));
  $("close-cancel").addEventListener("click", () => {
    ask(false);
    $("detail-close").focus();
  });
  $("close-confirmed").addEventListener("click", async () => {
    $("close-confirmed").disabled = true;
    try {
      await api(`/campaigns/${id}/state`, { method: "PUT", body: { state: "closed" } });
      ask(false);
      await refresh(id);
    } catch (error) {
      setStatus($("detail-feedback"), message(error), "error");
    } finally {
      $("close-confirmed").disabled = false;
    }
  });
}

async function main() {
  const me = await requireUser();
  renderHeader(me);
  const id = queryId("id");
  try {
    if (id !== null) {
      setUpClosing(id);
      await follow(id);
    }
    await listCampaigns();
    await setUpForm();
    setStatus($("campaigns-status"), "");
  } catch (error) {
    setStatus($("campaigns-status"), message(error), "error");
  }
}

main();
