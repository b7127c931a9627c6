// The subject page's legal hold and erasure (admins only): place or lift a hold
// (PUT/DELETE /subjects/{id}/legal-hold) and erase the subject once its code is typed again
// (POST /subjects/{id}/erase); the server checks everything again.
import { api, ApiError } from "./api.js";

const $ = (id) => document.getElementById(id);

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function say(text, { error = false } = {}) {
  const feedback = $("governance-feedback");
  feedback.textContent = text;
  feedback.hidden = !text;
  feedback.classList.toggle("error", error);
}

function showHold(hold) {
  $("hold-state").textContent = hold.held
    ? `Under a legal hold since ${new Date(hold.set_at).toLocaleString()}: ${hold.reason}`
    : "No legal hold: retention applies and the subject may be erased.";
  $("hold-clear").disabled = !hold.held;
  $("erase-subject").disabled = hold.held;
}

// The section's buttons are off while a request is in flight: a double click, or a click on
// Erase while a hold is being placed, sends one request, not two racing ones.
async function whileBusy(work) {
  const buttons = [...$("governance").querySelectorAll("button")];
  const enabled = buttons.filter((b) => !b.disabled);
  for (const b of enabled) b.disabled = true;
  try {
    return await work();
  } finally {
    for (const b of enabled) b.disabled = false;
  }
}

async function change(url, options, done) {
  say("");
  try {
    const hold = await whileBusy(() => api(url, options));
    showHold(hold);
    say(done);
  } catch (error) {
    say(message(error), { error: true });
  }
}

async function erase(subjectId, code) {
  const typed = $("erase-code").value.trim();
  if (typed !== code) {
    say(`Type ${code} exactly to erase this subject.`, { error: true });
    return;
  }
  try {
    const erased = await whileBusy(() =>
      api(`/subjects/${subjectId}/erase`, { method: "POST", body: { confirm_code: typed } }));
    for (const id of ["report-body", "report-actions", "report-status", "governance"]) $(id).hidden = true;
    $("report-title").textContent = "Subject erased";
    $("report-meta").textContent =
      `${erased.trials} trial${erased.trials === 1 ? "" : "s"} and ${erased.videos} video${erased.videos === 1 ? "" : "s"} removed; the audit log keeps that it happened.`;
  } catch (error) {
    say(`Not erased: ${message(error)}`, { error: true });
  }
}

// Shown whether or not the report can be drawn (a subject without trials has none).
export async function showGovernance(me, subjectId) {
  if (me.role !== "admin") return;
  const url = `/subjects/${subjectId}/legal-hold`;
  let code;
  try {
    const [subject, held] = await Promise.all([api(`/subjects/${subjectId}`), api("/legal-holds")]);
    code = subject.code;
    showHold(held.find((h) => h.subject_id === subjectId) ?? { held: false });
  } catch (error) {
    say(message(error), { error: true });
    return;
  }
  $("governance").hidden = false;
  $("hold-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const reason = $("hold-reason").value.trim();
    if (!reason) {
      say("Give the hold's reason (up to 200 characters).", { error: true });
      return;
    }
    change(url, { method: "PUT", body: { reason } }, "Hold placed.");
  });
  $("hold-clear").addEventListener("click", () => change(url, { method: "DELETE" }, "Hold lifted."));
  $("erase-form").addEventListener("submit", (event) => {
    event.preventDefault();
    erase(subjectId, code);
  });
}
