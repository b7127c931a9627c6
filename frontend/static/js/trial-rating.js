// The caller's own rating on the trial report: an instructor (or admin) linked to an expert
// scores the trial on that expert's scale with a comment (PUT /trials/{id}/my-rating).
import { api, ApiError } from "./api.js";
import { el, fill } from "./dom.js";

const $ = (id) => document.getElementById(id);

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function show(element, text) {
  element.textContent = text;
  element.hidden = !text;
}

function scaleOptions(scaleMax, current) {
  const points = Array.from({ length: scaleMax + 1 }, (_, i) => i);
  return [
    el("option", { value: "", selected: current === null }, "choose a score"),
    ...points.map((p) => el("option", { value: String(p), selected: current === p }, String(p))),
  ];
}

// A score to three decimals at most, marked "≈" where that is not its stored value (3 / 7).
export function points(value) {
  const shown = Number(value.toFixed(3));
  return shown === value ? String(shown) : `≈${shown}`;
}

// A rating as its rater gave it on their own scale first, then the 0-3 value the analyses
// read, unrounded ("4 / 5 — 2.4 on the 0-3 scale the analyses read").
export function ratingText(rating, expertScaleMax) {
  if (rating.score === null) return "not scored";
  if (rating.scale_min !== 0 || rating.scale_max !== 3) {
    return `${points(rating.score)} on ${points(rating.scale_min)}-${points(rating.scale_max)}`;
  }
  const analysis = `${points(rating.score)} on the 0-3 scale the analyses read`;
  if (rating.raw_score !== null && rating.raw_scale_max !== null) {
    const own = `${points(rating.raw_score)} / ${points(rating.raw_scale_max)}`;
    const proportion = (rating.raw_score * 3) / rating.raw_scale_max;
    const entered = Math.abs(proportion - rating.score) < 1e-9 ? "" : `, as entered (in proportion ${points(proportion)})`;
    return `${own} — ${analysis}${entered}`;
  }
  if (expertScaleMax === 3) return `${points(rating.score)} / 3`;
  return `${analysis} (the score on the expert's 0-${expertScaleMax} scale was not recorded)`;
}

function savedText(mine) {
  return `Saved: expert ${mine.expert.code} scores this trial ${ratingText(mine.rating, mine.expert.scale_max)}.`;
}

function showForm(mine) {
  const { expert, rating, native_score: native } = mine;
  const scale = expert.scale_max === 3 ? "0-3" : `0-${expert.scale_max}; the analyses read it in proportion on 0-3, unrounded`;
  $("my-rating-as").textContent = `You rate as ${expert.name} (expert ${expert.code}), whole points ${scale}.`;
  fill($("my-rating-score"), scaleOptions(expert.scale_max, native ?? null));
  $("my-rating-comment").value = rating ? rating.comment : "";
  if (rating && native === null) {
    show($("my-rating-saved"), `Stored as ${points(rating.score)} on the 0-3 scale without the score on 0-${expert.scale_max}; saving records yours on 0-${expert.scale_max}.`);
  }
  $("my-rating-form").hidden = false;
}

async function save(trialId, onSaved) {
  const error = $("my-rating-error");
  const value = $("my-rating-score").value;
  show(error, "");
  if (value === "") return show(error, "Choose a score first.");
  const button = $("my-rating-save");
  button.disabled = true;
  try {
    const mine = await api(`/trials/${trialId}/my-rating`, {
      method: "PUT", body: { score: Number(value), comment: $("my-rating-comment").value },
    });
    show($("my-rating-saved"), savedText(mine));
    await onSaved();
  } catch (err) {
    show(error, `Not saved: ${message(err)}`);
  } finally {
    button.disabled = false;
  }
}

// Show the form to accounts linked to an expert, a hint to unlinked instructors, nothing else.
export async function setupMyRating(trialId, role, onSaved) {
  if (!["admin", "instructor"].includes(role)) return;
  const mine = await api(`/trials/${trialId}/my-rating`);
  if (!mine.expert) {
    show($("my-rating-hint"), "To rate trials here, ask an admin to link your account to an expert.");
    return;
  }
  showForm(mine);
  $("my-rating-form").addEventListener("submit", (event) => {
    event.preventDefault();
    save(trialId, onSaved);
  });
}
