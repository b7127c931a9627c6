// Admin: the site's reference versions. Build one from chosen cohorts (a job, with its progress),
// activate one, and re-analyse old trials against the active version as a batch.
import { api, ApiError, newestOnly, requireUser, STALE } from "./api.js";
import { el, fill } from "./dom.js";
import { followJob, showJob } from "./jobs.js";

const $ = (id) => document.getElementById(id);

let versions = [];

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function show(element, text, { error = false, busy = false } = {}) {
  element.textContent = text;
  element.hidden = !text;
  element.classList.toggle("error", error);
  element.classList.toggle("loading", busy);
}

function when(timestamp) {
  if (!timestamp) return "—";
  return new Date(timestamp).toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

function builtFrom(provenance) {
  if (provenance.source === "campaign") {
    return `campaign ${provenance.campaign.name} · ${provenance.n_trials} trials (${provenance.n_rated} rated, ${provenance.n_surgeon} surgeons')`;
  }
  if (provenance.source !== "site") return "the shipped reference cohort";
  const names = provenance.cohorts.map((c) => c.name).join(", ");
  return `${names} · ${provenance.n_trials} trials (${provenance.n_rated} rated, ${provenance.n_surgeon} surgeons')`;
}

// Follow a job in the status line until it ends: the succeeded job (JobFailed otherwise).
function follow(job, label) {
  show($("reference-job-result"), "");
  return followJob(job, (current) => showJob($("reference-job"), current, label));
}

// What force may claim on a version: its evidence (computed by a job when it was stored).
const EVIDENCE = {
  ready: "kept", computing: "being computed", failed: "could not be computed", not_requested: "not computed",
};

function versionRow(version) {
  const action = version.is_active
    ? el("button", { type: "button", class: "secondary small", "data-reanalyse": version.id,
      "aria-label": `Re-analyse old trials against ${version.name}` }, "Re-analyse old trials")
    : el("button", { type: "button", class: "small", "data-activate": version.id,
      "aria-label": `Activate ${version.name}` }, "Activate");
  return el("tr", { "data-reference": version.id },
    el("td", {}, version.name || version.version),
    el("td", {}, el("code", {}, version.version)),
    el("td", {}, builtFrom(version.provenance)),
    el("td", { class: "date" }, when(version.created_at)),
    el("td", {}, version.is_active ? el("span", { class: "badge badge-active" }, "active") : "kept"),
    el("td", {}, EVIDENCE[version.evidence_state] ?? version.evidence_state),
    el("td", { class: "row-actions" }, action));
}

const newestVersions = newestOnly(); // two actions reloading at once: the older list is dropped
const newestBatches = newestOnly();

async function loadVersions() {
  const status = $("references-status");
  try {
    const answer = await newestVersions(() => api("/references"));
    if (answer === STALE) return;
    versions = answer;
    const table = $("references-table");
    fill(table.querySelector("tbody"), versions.map(versionRow));
    table.hidden = versions.length === 0;
    show(status, versions.length ? "" : "No reference is stored yet: the first fit stores the shipped one.");
  } catch (error) {
    show(status, `Could not load the reference versions: ${message(error)}`, { error: true });
  }
}

async function loadBatches() {
  const status = $("reanalyses-status");
  try {
    const batches = await newestBatches(() => api("/references/reanalyses"));
    if (batches === STALE) return;
    const names = new Map(versions.map((v) => [v.id, v.name || v.version]));
    const table = $("reanalyses-table");
    fill(table.querySelector("tbody"), batches.map((b) => el("tr", { "data-batch": b.id },
      el("td", { class: "date" }, when(b.created_at)),
      el("td", {}, names.get(b.reference_model_id) ?? `#${b.reference_model_id}`),
      el("td", {}, b.state),
      el("td", {}, String(b.n_trials)),
      el("td", {}, String(b.n_reanalysed)),
      el("td", { title: Object.entries(b.failures).map(([t, why]) => `${t}: ${why}`).join("\n") || null },
        String(b.n_failed)))));
    table.hidden = batches.length === 0;
    show(status, batches.length ? "" : "No re-analysis yet.");
  } catch (error) {
    show(status, `Could not load the re-analysis batches: ${message(error)}`, { error: true });
  }
}

async function loadCohorts() {
  const cohorts = await api("/cohorts");
  const boxes = cohorts.map((c) => el("label", {},
    el("input", { type: "checkbox", name: "cohort", value: c.id, checked: c.is_reference }), ` ${c.name}`));
  fill($("reference-cohorts"), el("legend", {}, "Cohorts"), boxes);
}

async function build(event) {
  event.preventDefault();
  const error = $("reference-build-error");
  const name = $("reference-name").value.trim();
  const cohortIds = [...document.querySelectorAll("#reference-cohorts input:checked")].map((i) => Number(i.value));
  if (!name) return show(error, "Name the version (what reports will print).", { error: true });
  if (!cohortIds.length) return show(error, "Choose at least one cohort.", { error: true });
  show(error, "");
  const button = $("reference-build");
  button.disabled = true;
  try {
    const body = { name, cohort_ids: cohortIds, include_unrated: $("reference-include-unrated").checked };
    const job = await follow(await api("/references/builds", { method: "POST", body }), "Building");
    const result = await api(`/jobs/${job.id}/result`);
    show($("reference-job-result"), result.created
      ? `Built “${result.name}” (${result.version}); activate it to use it for new fits.`
      : `Nothing new: these trials and ratings give the stored version “${result.name}” (${result.version}).`);
    await loadVersions();
  } catch (failure) {
    show(error, `Could not build: ${message(failure)}`, { error: true });
  } finally {
    button.disabled = false;
  }
}

async function onVersionsClick(event) {
  const button = event.target.closest("button");
  if (!button) return;
  const feedback = $("references-feedback");
  button.disabled = true;
  try {
    if (button.dataset.activate) {
      const row = await api(`/references/${button.dataset.activate}/activate`, { method: "POST" });
      show(feedback, `“${row.name}” is active: new fits are projected on it.`);
      await loadVersions();
    } else if (button.dataset.reanalyse) {
      const body = { reference_id: Number(button.dataset.reanalyse) };
      const batch = await api("/references/reanalyses", { method: "POST", body });
      await loadBatches();
      try {
        await follow(await api(`/jobs/${batch.job_id}`), `Re-analysing ${batch.n_trials} trials`);
        const done = await api(`/references/reanalyses/${batch.id}`);
        show($("reference-job-result"),
          `Re-analysed ${done.n_reanalysed} of ${done.n_trials} trials; ${done.n_failed} failed.`);
      } finally {
        await loadBatches();
      }
    }
  } catch (error) {
    show(feedback, message(error), { error: true });
  } finally {
    button.disabled = false;
  }
}

async function main() {
  const me = await requireUser();
  if (me.role !== "admin") return;
  $("reference-name").value = `Site reference ${new Date().toISOString().slice(0, 10)}`;
  $("reference-build-form").addEventListener("submit", build);
  $("references-table").addEventListener("click", onVersionsClick);
  await loadVersions();
  await Promise.all([loadBatches(), loadCohorts()]);
}

main();
