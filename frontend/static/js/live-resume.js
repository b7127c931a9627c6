// The Live page's recordings in progress: a station whose browser was closed mid-trial finds
// its recording trials here (its own running sessions, and for an instructor those of the
// trials they may see) and resumes, stops or discards them (recordings.js). Hidden once the
// page shows a live trial.
import { requireUser } from "./api.js";
import { el, fill } from "./dom.js";
import { describeRecording, loadRecordings, showRecordingControls } from "./recordings.js";

const card = document.getElementById("recordings");
const list = document.getElementById("recordings-list");
const note = document.getElementById("recordings-status");
const live = document.getElementById("live");

function item(recording) {
  const controls = el("div", { class: "recording-controls" });
  showRecordingControls(controls, recording, show);
  return el("li", { class: "recording", "data-trial": recording.trial_id },
    el("strong", {}, `Trial ${recording.trial_label}`),
    ` · ${recording.subject_code} · `,
    describeRecording(recording),
    controls);
}

async function show() {
  let rows;
  try {
    rows = await loadRecordings();
  } catch (error) {
    note.textContent = `Could not list the recordings in progress: ${error.message}`;
    note.hidden = false;
    card.hidden = !live.hidden;
    return;
  }
  note.hidden = true;
  fill(list, rows.map(item));
  card.hidden = rows.length === 0 || !live.hidden;
}

async function main() {
  if (new URLSearchParams(location.search).get("trial")) return; // watching one already
  new MutationObserver(() => { if (!live.hidden) card.hidden = true; })
    .observe(live, { attributes: true, attributeFilter: ["hidden"] });
  await requireUser();
  await show();
}

main();
