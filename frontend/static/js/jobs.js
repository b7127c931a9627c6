// Long work (fits, simulations) runs as a job: its POST answers 202 with the job, which this
// module follows by polling /api/v1/jobs/{id}, showing its progress bar and message.

import { api, ApiError } from "./api.js";
import { el, fill } from "./dom.js";

const POLL_MS = 500;

// A job that ended failed: its error reads like any API error.
export class JobFailed extends ApiError {
  constructor(job) {
    super(422, { error: { code: "job_failed", message: job.error || job.message || "the job failed" } });
    this.job = job;
  }
}

// Follow `job` until it ends, calling onProgress(job) after every poll: the succeeded job.
export async function followJob(job, onProgress = () => {}) {
  let current = job;
  for (;;) {
    onProgress(current);
    if (current.state === "succeeded") return current;
    if (current.state === "failed") throw new JobFailed(current);
    await new Promise((resolve) => setTimeout(resolve, POLL_MS));
    current = await api(`/jobs/${current.id}`);
  }
}

// What a succeeded job made: its own result, or the resource its result_url names.
export function jobResult(job) {
  return api(job.result_url.replace(/^\/api\/v1/, ""));
}

// Show `job` in `element` (a status line): "label: [progress bar] 40 % · message".
export function showJob(element, job, label) {
  const percent = Math.round(100 * job.progress);
  fill(element, `${label}: `,
    el("progress", { max: "1", value: String(job.progress), "aria-label": `${label}, ${percent} %` }),
    ` ${percent} % · ${job.message}`);
  element.hidden = false;
}

// POST `body` to `path`, follow the job it answers with in `element`: the job's result.
export async function runJob(path, body, element, label) {
  const job = await api(path, { method: "POST", body });
  return jobResult(await followJob(job, (current) => showJob(element, current, label)));
}
