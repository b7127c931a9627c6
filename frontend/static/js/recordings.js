// Recording trials a station finds again (GET /ingest/recordings): after a closed browser, the
// Live page, the Trials list and the trial report offer to resume, stop or discard them. Discard
// asks in the page first, naming what goes, and sends the incision count it showed, so the
// server refuses (409) if the trial holds more by then.
import { api, ApiError } from "./api.js";
import { el, fill } from "./dom.js";

export function loadRecordings() {
  return api("/ingest/recordings");
}

function explain(error) {
  return error instanceof ApiError ? error.message : "the server cannot be reached";
}

function plural(n, word) {
  return `${n.toLocaleString()} ${word}${n === 1 ? "" : "s"}`;
}

// One line saying where the recording stands.
export function describeRecording(r) {
  const parts = [`${r.incisions} / ${r.incisions_per_trial} incisions`, plural(r.samples, "sample")];
  if (r.state === "running") {
    parts.push(r.started_by_you ? "recording (started by you)" : "recording (started by another account)");
  } else {
    parts.push(r.ended_reason ? `stopped: ${r.ended_reason}` : `session ${r.state}`);
  }
  return parts.join(" · ");
}

// Resume (its live view: the running session, or a new one once stopped), Stop (the running
// session) and Discard, in `container`; `changed()` runs after a stop or a discard.
export function showRecordingControls(container, recording, changed, options = {}) {
  const { resume = true } = options;
  const status = el("span", { class: "recording-note", role: "status" });
  const actions = [];
  if (resume) {
    const label = recording.state === "running" ? "Resume" : "Resume recording";
    actions.push(el("a", { class: "button", href: `/live?trial=${recording.trial_id}`, "data-action": "resume" }, label));
  }
  if (recording.state === "running") {
    const stop = el("button", { type: "button", "data-action": "stop" }, "Stop");
    stop.addEventListener("click", async () => {
      stop.disabled = true;
      try {
        await api(`/ingest/sessions/${recording.session_id}/stop`, { method: "POST" });
      } catch (error) {
        status.textContent = `Could not stop: ${explain(error)}.`;
        stop.disabled = false;
        return;
      }
      changed();
    });
    actions.push(stop);
  }
  const discard = el("button", { type: "button", class: "danger", "data-action": "discard" }, "Discard");
  discard.addEventListener("click", () => confirmDiscard(container, recording, changed, options));
  actions.push(discard);
  fill(container, el("span", { class: "recording-actions" }, actions), status);
}

// The page's own confirmation: what is deleted, then Discard or Keep.
function confirmDiscard(container, recording, changed, options) {
  const status = el("span", { class: "recording-note", role: "status" });
  const what = recording.incisions
    ? `its ${plural(recording.incisions, "incision")} and ${plural(recording.samples, "sample")}`
    : `its ${plural(recording.samples, "sample")} (no incisions yet)`;
  const yes = el("button", { type: "button", class: "danger", "data-action": "confirm-discard" }, "Yes, discard");
  const keep = el("button", { type: "button", "data-action": "keep" }, "Keep it");
  const question = el("span", { class: "recording-confirm", role: "alert" },
    `Discard trial ${recording.trial_label} with ${what}? This stops its recording and cannot be undone.`);
  keep.addEventListener("click", () => showRecordingControls(container, recording, changed, options));
  yes.addEventListener("click", async () => {
    yes.disabled = keep.disabled = true;
    try {
      await api(`/ingest/recordings/${recording.trial_id}/discard`, {
        method: "POST",
        body: { incisions: recording.incisions },
      });
    } catch (error) {
      status.textContent = `Could not discard: ${explain(error)}.`;
      yes.disabled = keep.disabled = false;
      return;
    }
    changed({ discarded: true });
  });
  fill(container, question, el("span", { class: "recording-actions" }, yes, keep), status);
}

// The controls in each cell marked data-recording-cell="<trial id>" of a list (the Trials list).
export async function controlsInCells(root, changed) {
  const cells = [...root.querySelectorAll("[data-recording-cell]")];
  if (!cells.length) return;
  let rows;
  try {
    rows = await loadRecordings();
  } catch (error) {
    for (const cell of cells) cell.textContent = `Recording controls unavailable: ${explain(error)}.`;
    return;
  }
  const byTrial = new Map(rows.map((r) => [r.trial_id, r]));
  for (const cell of cells) {
    const recording = byTrial.get(Number(cell.dataset.recordingCell));
    if (recording) showRecordingControls(cell, recording, changed);
  }
}

// The trial report of a recording trial: where it stands and its controls in `panel`; after a
// discard the Trials list opens, after a stop the report shows the trial again.
export async function showTrialRecording(panel, trialId) {
  let recording;
  try {
    recording = (await loadRecordings()).find((r) => r.trial_id === trialId);
  } catch (error) {
    fill(panel, `Recording controls unavailable: ${explain(error)}.`);
    panel.hidden = false;
    return;
  }
  if (!recording) return; // recording, but no session ever started: nothing to resume or stop
  const controls = el("div", { class: "recording-controls" });
  showRecordingControls(controls, recording, (outcome) => {
    if (outcome && outcome.discarded) location.assign("/trials");
    else location.reload();
  });
  fill(panel, el("p", {}, `This trial is still recording: ${describeRecording(recording)}.`), controls);
  panel.hidden = false;
}
