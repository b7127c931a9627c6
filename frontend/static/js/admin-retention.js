// Admin: the site's retention policy (GET/PUT /retention): days trials, raw samples, videos and
// audit rows are kept; an empty field keeps that kind. Checked here and again by the server.
import { api, ApiError, requireUser } from "./api.js";

const $ = (id) => document.getElementById(id);
const FIELDS = { trials_days: "retention-trials", samples_days: "retention-samples",
  videos_days: "retention-videos", audit_days: "retention-audit" };
const MAX_DAYS = 36500;

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function show(element, text, { error = false } = {}) {
  element.textContent = text;
  element.hidden = !text;
  element.classList.toggle("error", error);
}

function fillForm(policy) {
  for (const [name, id] of Object.entries(FIELDS)) {
    $(id).value = policy[name] === null ? "" : String(policy[name]);
  }
  $("retention-source").textContent = policy.stored
    ? `Stored ${new Date(policy.updated_at).toLocaleString()}.`
    : "No policy stored yet: videos follow FORCESKILL_VIDEO_RETENTION_DAYS, nothing else is deleted for age.";
}

function readForm() {
  const body = {};
  for (const [name, id] of Object.entries(FIELDS)) {
    const text = $(id).value.trim();
    if (text === "") {
      body[name] = null;
      continue;
    }
    const days = Number(text);
    if (!Number.isInteger(days) || days < 1 || days > MAX_DAYS) {
      throw new RangeError(`${$(id).labels[0].textContent}: whole days from 1 to ${MAX_DAYS}, or empty.`);
    }
    body[name] = days;
  }
  return body;
}

async function save(event) {
  event.preventDefault();
  const error = $("retention-error");
  show(error, "");
  let body;
  try {
    body = readForm();
  } catch (refused) {
    show(error, refused.message, { error: true });
    return;
  }
  try {
    fillForm(await api("/retention", { method: "PUT", body }));
    show($("retention-feedback"), "Policy saved; the next sweep applies it.");
  } catch (failed) {
    show(error, `Could not save the policy: ${message(failed)}`, { error: true });
  }
}

async function main() {
  const me = await requireUser();
  if (me.role !== "admin") return;
  $("retention-form").addEventListener("submit", save);
  try {
    fillForm(await api("/retention"));
  } catch (failed) {
    show($("retention-feedback"), `Could not load the policy: ${message(failed)}`, { error: true });
  }
}

main();
