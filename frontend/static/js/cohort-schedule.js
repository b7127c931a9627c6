// The cohort's feedback schedule, set by its instructors and admins: the cohort's default (with
// the days a retention test waits after practice) and one subject's override. Trials already
// created keep the schedule they were recorded under.
import { api, apiAll, ApiError } from "./api.js";
import { el, fill } from "./dom.js";

const KINDS = {
  continuous: "Continuous (force always shown)",
  bandwidth: "Bandwidth (only outside the band)",
  faded: "Faded (fewer incisions each trial)",
  summary: "Summary after the trial",
  none: "None while recording",
};

const options = (extra) => [...extra, ...Object.entries(KINDS).map(([value, text]) => el("option", { value }, text))];

function explain(error) {
  return error instanceof ApiError ? error.message : "the server cannot be reached";
}

let latest = 0; // the newest showSchedule call: an older one that answers late shows nothing

// Fill `container` with the two small forms for cohort `cohortId` (or empty it for none).
export async function showSchedule(container, cohortId) {
  latest += 1;
  const mine = latest;
  if (!cohortId) {
    fill(container);
    container.hidden = true;
    return;
  }
  const [cohort, subjects] = await Promise.all([
    api(`/progression/cohorts/${cohortId}/schedule`),
    apiAll(`/subjects?cohort_id=${cohortId}`),
  ]);
  const kind = el("select", { id: "schedule-kind" }, options([]));
  kind.value = cohort.kind;
  const days = el("input", { id: "schedule-retention", type: "number", min: "1", max: "365", step: "1", value: String(cohort.retention_days) });
  const status = el("p", { id: "schedule-status", class: "status", role: "status" });
  const subject = el("select", { id: "schedule-subject" }, subjects.map((s) => el("option", { value: String(s.id) }, s.code)));
  const override = el("select", { id: "schedule-override" }, options([el("option", { value: "" }, "The cohort's default")]));
  const say = (text, bad = false) => {
    status.textContent = text;
    status.classList.toggle("error", bad);
  };
  // The chosen subject's override; its select waits disabled, so a late answer never replaces
  // a choice made meanwhile.
  const showOverride = async () => {
    if (!subject.value) return;
    override.disabled = true;
    try {
      const read = await api(`/progression/subjects/${subject.value}/schedule`);
      override.value = read.override ?? "";
    } finally {
      override.disabled = false;
    }
  };
  const save = async (event) => {
    event.preventDefault();
    try {
      await api(`/progression/cohorts/${cohortId}/schedule`, { method: "PUT", body: { kind: kind.value, retention_days: Number(days.value) } });
      if (subject.value) {
        await api(`/progression/subjects/${subject.value}/schedule`, { method: "PUT", body: { kind: override.value || null } });
      }
      say("Saved: new trials record under it; earlier trials keep theirs.");
    } catch (error) {
      say(`Not saved: ${explain(error)}.`, true);
    }
  };
  subject.addEventListener("change", () => showOverride().catch((error) => say(explain(error), true)));
  const form = el("form", { id: "schedule-form", class: "filters", "aria-label": "Feedback schedule", "data-cohort": String(cohortId) },
    el("label", { for: "schedule-kind" }, "Cohort default"), kind,
    el("label", { for: "schedule-retention" }, "Retention test after (days)"), days,
    subjects.length ? [el("label", { for: "schedule-subject" }, "Subject"), subject,
      el("label", { for: "schedule-override" }, "Their schedule"), override] : null,
    el("button", { type: "submit", class: "primary" }, "Save schedule"),
  );
  form.addEventListener("submit", save);
  await showOverride(); // before the form shows: nothing chosen in it is overwritten
  if (mine !== latest) return; // another cohort was chosen meanwhile
  fill(container,
    el("h2", {}, "Feedback schedule"),
    el("p", { class: "hint" }, "What the Live page shows while a trial records. Each trial keeps the schedule in force when it was created; a retention test records with feedback off."),
    form, status);
  container.hidden = false;
}
