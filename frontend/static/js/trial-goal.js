// The trainee's goal for a trial (set on the Live page before it) and their rating of it after:
// shown to whoever reads the report, the form only to the trainee who cut the trial.
import { api, ApiError } from "./api.js";
import { setStatus } from "./plots.js";

function goalSentence(goal) {
  if (!goal) return "No goal was set for this trial.";
  const target = goal.metric
    ? ` Target: ${goal.metric.replace("_", " ")} ${goal.comparison} ${goal.value} ${goal.unit}: ${goal.met === null ? `not judged (${goal.judged})` : `${goal.met ? "met" : "not met"} (${goal.judged})`}.`
    : "";
  return `Goal: ${goal.text || "(a target only)"}.${target}`;
}

function selfSentence(self) {
  if (!self) return "Not rated by the trainee yet.";
  return `The trainee rated this trial ${self.score} of 3${self.comment ? `: “${self.comment}”` : "."}`;
}

// Show the goal panel of trial `trial`; `me` the caller (their subject may be the trial's).
export async function showGoal(trial, me) {
  const panel = document.getElementById("goal-panel");
  const read = await api(`/progression/trials/${trial.id}/goal`);
  const show = (r) => {
    document.getElementById("goal-text").textContent = goalSentence(r.goal);
    document.getElementById("self-text").textContent = selfSentence(r.self_assessment);
  };
  show(read);
  const form = document.getElementById("self-form");
  const own = me.role === "trainee" && me.subject_id === trial.subject_id && trial.status !== "recording";
  form.hidden = !own;
  if (own && read.self_assessment) {
    document.getElementById("self-score").value = String(read.self_assessment.score);
    document.getElementById("self-comment").value = read.self_assessment.comment;
  }
  const status = document.getElementById("self-status");
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const body = { score: Number(document.getElementById("self-score").value), comment: document.getElementById("self-comment").value };
    try {
      show(await api(`/progression/trials/${trial.id}/self-assessment`, { method: "PUT", body }));
      setStatus(status, "Saved.");
    } catch (error) {
      setStatus(status, `Not saved: ${error instanceof ApiError ? error.message : "the server cannot be reached"}.`, "error");
    }
  });
  panel.hidden = false;
}
