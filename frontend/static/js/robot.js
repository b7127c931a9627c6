// The Robot lab: DMP rollouts of a demonstration, simulated rho studies (watched iteration by
// iteration), the optimal rho per expert, generated trajectories and the medium experiment.
import { api, ApiError, newestOnly, requireUser, STALE } from "./api.js";
import { renderFigure } from "./plots.js";
import { el, fill } from "./dom.js";
import { runJob } from "./jobs.js";
import { renderHeader } from "./shell.js";

const $ = (id) => document.getElementById(id);
const KIND_LABEL = { regular: "Regular", constrained: "Constrained", optimised: "Optimised" };
let me = null;
let currentStudy = null;

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function fmt(value, digits = 2) {
  if (value === null || value === undefined || Number.isNaN(value)) return "—";
  return Number(value).toFixed(digits);
}

function sci(value) {
  return value === null || value === undefined ? "—" : Number(value).toExponential(2);
}

function setStatus(element, text, { error = false, busy = false } = {}) {
  element.textContent = text;
  element.hidden = !text;
  element.classList.toggle("error", error);
  element.classList.toggle("loading", busy);
  element.setAttribute("aria-busy", busy ? "true" : "false");
}

function showError(element, text) {
  element.textContent = text || "";
  element.hidden = !text;
}

function busy(buttons, on) {
  for (const button of buttons) button.disabled = on;
}

// POST a CSV body with the session's CSRF token (api() sends JSON only).
async function postCsv(path, text) {
  const response = await fetch(`/api/v1${path}`, {
    method: "POST",
    credentials: "same-origin",
    headers: { "Content-Type": "text/csv", "X-CSRF-Token": me.csrf_token },
    body: text,
  });
  const data = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(response.status, data);
  return data;
}

// ---- movement primitives --------------------------------------------------------------

async function loadDemonstrations(selectId = null) {
  const select = $("demo-select");
  const page = await api("/robot/demonstrations?page_size=100");
  select.replaceChildren();
  if (page.items.length === 0) {
    select.add(new Option("No demonstration yet: add the numerical example or upload a CSV", ""));
  }
  for (const demo of page.items) {
    const label = `${demo.name} · ${demo.n_samples} samples, ${fmt(demo.duration_s, 2)} s`;
    select.add(new Option(label, demo.id));
  }
  if (selectId !== null) select.value = String(selectId);
  $("dmp-run").disabled = page.items.length === 0;
}

async function addExample() {
  const button = $("demo-example");
  showError($("dmp-error"), "");
  busy([button], true);
  setStatus($("dmp-status"), "Generating the numerical example…", { busy: true });
  try {
    const demo = await api("/robot/demonstrations/example", { method: "POST" });
    await loadDemonstrations(demo.id);
    setStatus($("dmp-status"), `Added “${demo.name}” (${demo.n_samples} samples). Choose rollouts and roll out.`);
  } catch (error) {
    setStatus($("dmp-status"), "");
    showError($("dmp-error"), `Could not add the example: ${message(error)}`);
  } finally {
    busy([button], false);
  }
}

async function uploadCsv(event) {
  const file = event.target.files[0];
  if (!file) return;
  showError($("dmp-error"), "");
  setStatus($("dmp-status"), `Uploading ${file.name}…`, { busy: true });
  try {
    const text = await file.text();
    const name = encodeURIComponent(file.name.replace(/\.csv$/i, "").slice(0, 120) || "Uploaded demonstration");
    const demo = await postCsv(`/robot/demonstrations?name=${name}`, text);
    await loadDemonstrations(demo.id);
    setStatus($("dmp-status"), `Uploaded “${demo.name}”: ${demo.n_samples} samples over ${fmt(demo.duration_s, 2)} s.`);
  } catch (error) {
    setStatus($("dmp-status"), "");
    showError($("dmp-error"), `${file.name} was not stored: ${message(error)}`);
  } finally {
    event.target.value = "";
  }
}

function optionalNumber(id) {
  const raw = $(id).value.trim();
  return raw === "" ? null : Number(raw);
}

function rolloutBody() {
  const kinds = [...document.querySelectorAll('#dmp-form input[name="kind"]:checked')].map((b) => b.value);
  if (kinds.length === 0) throw new Error("Choose at least one rollout.");
  const body = { kinds, trajectories: false };
  const tau = optionalNumber("dmp-tau");
  if (tau !== null) {
    if (!(tau > 0)) throw new Error("τ must be a positive number of seconds.");
    body.tau = tau;
  }
  const goal = ["dmp-goal-x", "dmp-goal-y", "dmp-goal-z"].map(optionalNumber);
  if (goal.some((v) => v !== null)) {
    if (goal.some((v) => v === null || !Number.isFinite(v))) throw new Error("Give all three goal coordinates, or none.");
    body.goal = goal;
  }
  return body;
}

async function rollOut(event) {
  event.preventDefault();
  showError($("dmp-error"), "");
  const id = $("demo-select").value;
  if (!id) {
    showError($("dmp-error"), "Add or upload a demonstration first.");
    return;
  }
  let body;
  try {
    body = rolloutBody();
  } catch (error) {
    showError($("dmp-error"), error.message);
    return;
  }
  const buttons = [$("dmp-run"), $("demo-example")];
  busy(buttons, true);
  setStatus($("dmp-status"), "Fitting the DMP and integrating the rollouts…", { busy: true });
  try {
    const result = await runJob(`/robot/demonstrations/${id}/rollouts`, body, $("dmp-status"),
      "DMP rollouts");
    const rows = result.summaries.map((s) => el("tr", { "data-kind": s.kind },
      el("th", { scope: "row" }, KIND_LABEL[s.kind]),
      el("td", { class: "num" }, fmt(s.position_rmse_m * 1000, 3)),
      el("td", { class: "num" }, sci(s.max_residual_m_per_s)),
      el("td", { class: "num" }, fmt(s.rollout_seconds, 3)),
      el("td", { class: "num" }, String(s.samples))));
    rows.unshift(el("tr", { "data-kind": "demonstration" },
      el("th", { scope: "row" }, "Demonstration"), el("td", { class: "num" }, "—"),
      el("td", { class: "num" }, sci(result.demonstration_max_residual_m_per_s)),
      el("td", { class: "num" }, "—"), el("td", { class: "num" }, "—")));
    fill($("dmp-table").querySelector("tbody"), rows);
    $("dmp-results").hidden = false;
    await renderFigure("dmp-path", result.figures.path_3d);
    await renderFigure("dmp-traces", result.figures.traces);
    await renderFigure("dmp-residual", result.figures.residual);
    setStatus($("dmp-status"), "Rollouts done. Drag the 3D view to turn it; hover for values.");
  } catch (error) {
    setStatus($("dmp-status"), `The rollout failed: ${message(error)}`, { error: true });
  } finally {
    busy(buttons, false);
  }
}

// ---- sawing-parameter studies ---------------------------------------------------------

function studyRow(study) {
  return el("tr", {},
    el("td", {}, study.name),
    el("td", {}, study.objective_label),
    el("td", {}, study.simulated ? el("span", { class: "badge source-simulated" }, "simulated") : "robot"),
    el("td", { class: "num" }, String(study.iteration)),
    el("td", { class: "num" }, fmt(study.best_rho, 1)),
    el("td", {}, el("button", {
      type: "button", class: "link-button", "data-study": study.id, "aria-label": `Open study ${study.name}`,
    }, "Open")));
}

async function loadStudies() {
  const page = await api("/robot/studies?page_size=20");
  fill($("studies-table").querySelector("tbody"), page.items.map(studyRow));
  $("studies-table").hidden = page.items.length === 0;
  $("studies-empty").hidden = page.items.length > 0;
}

function observationRows(observations) {
  return observations.map((o) => el("tr", {},
    el("td", { class: "num" }, String(o.iteration)), el("td", { class: "num" }, fmt(o.rho, 2)),
    el("td", { class: "num" }, fmt(o.value, 3)), el("td", {}, o.simulated ? "SIMULATED phantom" : o.source)));
}

const newestFigures = newestOnly(); // moving the slider or opening another study drops older figures
const newestStudy = newestOnly();

async function showIteration(iteration) {
  const figures = await newestFigures(() => api(`/robot/studies/${currentStudy.id}/figures?iteration=${iteration}`));
  if (figures === STALE) return;
  $("study-iteration-value").textContent = `${iteration} of ${currentStudy.iteration}`;
  await renderFigure("study-gp", figures.posterior);
  if (figures.features) await renderFigure("study-features", figures.features);
  $("study-features").hidden = !figures.features;
}

async function showStudy(study, observations) {
  currentStudy = study;
  $("study-view").hidden = false;
  $("study-banner").textContent = study.simulated
    ? `${study.simulated_label}. Study “${study.name}”, reference ${study.reference_version}.`
    : `Robot study “${study.name}”: results told by the robot over the REST API.`;
  const objective = el("strong", {}, study.objective_label);
  fill($("study-summary"), study.iteration
    ? [objective, ": best ρ = ", el("strong", {}, fmt(study.best_rho, 2)),
      ` (objective ${fmt(study.best_value, 3)} ${study.objective_unit}) after ${study.iteration} iteration(s).`]
    : [objective, ": no observations yet."]);
  fill($("study-table").querySelector("tbody"), observationRows(observations));
  const slider = $("study-iteration");
  slider.max = String(Math.max(1, study.iteration));
  slider.value = slider.max;
  slider.disabled = study.iteration < 2;
  if (study.iteration > 0) await showIteration(study.iteration);
}

async function openStudy(id) {
  setStatus($("study-status"), "Loading the study…", { busy: true });
  try {
    const answer = await newestStudy(() => Promise.all([api(`/robot/studies/${id}`), api(`/robot/studies/${id}/history`)]));
    if (answer === STALE) return; // another study was opened meanwhile
    const [study, history] = answer;
    await showStudy(study, history.observations);
    setStatus($("study-status"), "");
  } catch (error) {
    setStatus($("study-status"), `Could not open the study: ${message(error)}`, { error: true });
  }
}

function studyInputs() {
  const [kind, target] = $("study-objective").value.split(":");
  const iterations = Number($("study-iterations").value);
  const seed = Number($("study-seed").value);
  if (!Number.isInteger(iterations) || iterations < 1 || iterations > 30) throw new Error("Iterations must be a whole number from 1 to 30.");
  if (!Number.isInteger(seed) || seed < 0) throw new Error("The seed must be a whole number of at least 0.");
  const settingsMode = $("study-settings").value;
  return { kind, target, iterations, seed, settingsMode };
}

async function runStudy(event) {
  event.preventDefault();
  showError($("study-error"), "");
  let inputs;
  try {
    inputs = studyInputs();
  } catch (error) {
    showError($("study-error"), error.message);
    return;
  }
  const buttons = [$("study-run"), $("expert-sweep")];
  busy(buttons, true);
  setStatus($("study-status"), "Creating the study (the first one builds the reference model)…", { busy: true });
  try {
    const label = $("study-objective").selectedOptions[0].textContent;
    let study = await api("/robot/studies", {
      method: "POST",
      body: {
        name: `${label} · ${inputs.settingsMode} settings · seed ${inputs.seed}`, mode: "simulated",
        objective: inputs.kind, target: inputs.target, seed: inputs.seed,
        max_iterations: inputs.iterations, settings_mode: inputs.settingsMode,
      },
    });
    const observations = [];
    for (let i = 1; i <= inputs.iterations; i += 1) {
      const run = await runJob(`/robot/studies/${study.id}/run`, { iterations: 1 }, $("study-status"),
        `Iteration ${i} of ${inputs.iterations}: cutting simulated trials`);
      study = run.study;
      observations.push(...run.observations);
      await showStudy(study, observations);
    }
    setStatus($("study-status"), `Done: best ρ = ${fmt(study.best_rho, 2)} after ${study.iteration} simulated iterations.`);
    await loadStudies();
  } catch (error) {
    setStatus($("study-status"), `The study stopped: ${message(error)}`, { error: true });
  } finally {
    busy(buttons, false);
  }
}

async function expertSweep() {
  showError($("study-error"), "");
  let inputs;
  try {
    inputs = studyInputs();
  } catch (error) {
    showError($("study-error"), error.message);
    return;
  }
  const buttons = [$("study-run"), $("expert-sweep")];
  busy(buttons, true);
  setStatus($("study-status"), `Running one simulated study per expert (${inputs.iterations} iterations each)…`, { busy: true });
  try {
    const sweep = await runJob("/robot/studies/expert-sweep",
      { iterations: Math.min(inputs.iterations, 20), seed: inputs.seed }, $("study-status"), "Expert sweep");
    fill($("sweep-table").querySelector("tbody"), sweep.items.map((item) => el("tr", {},
      el("th", { scope: "row" }, `Expert ${item.expert}`), el("td", { class: "num" }, fmt(item.best_rho, 2)),
      el("td", { class: "num" }, fmt(item.best_value, 2)),
      el("td", {}, el("button", {
        type: "button", class: "link-button", "data-study": item.study_id,
        "aria-label": `Open the study of expert ${item.expert}`,
      }, "Open")))));
    $("sweep-view").hidden = false;
    setStatus($("study-status"), "Optimal ρ per expert found (SIMULATED phantom).");
    await loadStudies();
  } catch (error) {
    setStatus($("study-status"), `The expert sweep failed: ${message(error)}`, { error: true });
  } finally {
    busy(buttons, false);
  }
}

async function showSawing() {
  const button = $("sawing-show");
  busy([button], true);
  setStatus($("study-status"), "Generating trajectories…", { busy: true });
  try {
    const result = await api("/robot/sawing/trajectories?rho=1&rho=4&rho=7&rho=10&seed=0");
    $("sawing-figure").hidden = false;
    await renderFigure("sawing-figure", result.figure);
    setStatus($("study-status"), "Generated trajectories for ρ = 1, 4, 7 and 10 (same random innovations).");
  } catch (error) {
    setStatus($("study-status"), `Could not generate trajectories: ${message(error)}`, { error: true });
  } finally {
    busy([button], false);
  }
}

// ---- medium classification ------------------------------------------------------------

async function runMedium(event) {
  event.preventDefault();
  showError($("medium-error"), "");
  const boundaries = Number($("medium-boundaries").value);
  const seed = Number($("medium-seed").value);
  if (!Number.isInteger(boundaries) || boundaries < 20 || boundaries > 1000) {
    showError($("medium-error"), "Boundaries must be a whole number from 20 to 1000.");
    return;
  }
  if (!Number.isInteger(seed) || seed < 0) {
    showError($("medium-error"), "The seed must be a whole number of at least 0.");
    return;
  }
  busy([$("medium-run")], true);
  setStatus($("medium-status"), "Collecting traces, training the classifier and cutting…", { busy: true });
  try {
    const result = await runJob("/robot/medium/experiments", { seed, n_boundaries: boundaries },
      $("medium-status"), "Two-medium experiment");
    const ci = ([low, high]) => `${fmt(low * 100, 1)}-${fmt(high * 100, 1)} %`;
    fill($("medium-summary"), `${result.simulated_label}. Open loop `,
      el("strong", {}, `${fmt(result.open_loop_rate * 100, 1)} %`), ` (95 % CI ${ci(result.open_loop_ci)}), closed loop `,
      el("strong", {}, `${fmt(result.closed_loop_rate * 100, 1)} %`), ` (95 % CI ${ci(result.closed_loop_ci)})`,
      ` over ${result.n_boundaries} boundaries; McNemar p = ${sci(result.paired_p_value)}.`);
    $("medium-results").hidden = false;
    await renderFigure("medium-figure", result.figure);
    setStatus($("medium-status"), "");
  } catch (error) {
    setStatus($("medium-status"), `The experiment failed: ${message(error)}`, { error: true });
  } finally {
    busy([$("medium-run")], false);
  }
}

// ---- start ----------------------------------------------------------------------------

// ---- the phantom against the thesis ---------------------------------------------------

const FEATURE_LABEL = {
  smoothness: "Smoothness", consistency: "Consistency", confidence: "Confidence",
  energy: "Energy", amplitude: "Amplitude",
};

const FIRM_SUPPORT = 0.8; // a check that holds in fewer seed resamples is shown as not firm

function plateauText(plateau) {
  return plateau.map(([low, high]) => (low === high ? fmt(low, 1) : `${fmt(low, 1)}–${fmt(high, 1)}`)).join(", ");
}

function phantomFeatureRow(name, report) {
  const thesisR = report.thesis.correlations[name];
  const cells = [el("th", { scope: "row" }, FEATURE_LABEL[name] || name),
    el("td", { class: "num" }, thesisR === null ? "not significant" : fmt(thesisR, 2))];
  for (const mode of ["thesis", "forceskill"]) {
    const feature = report.modes[mode]?.features[name];
    const interval = feature?.r_interval ?? [];
    cells.push(el("td", { class: "num", "data-mode": mode }, feature ? fmt(feature.r, 2) : "—"),
      el("td", { class: "num", "data-interval": mode },
        interval.length ? `${fmt(interval[0], 2)} to ${fmt(interval[1], 2)}` : "—"),
      el("td", { class: "num" }, feature ? sci(feature.p) : "—"));
  }
  return el("tr", { "data-feature": name }, cells);
}

function checkText(mode, result) {
  return ([check]) => `${check} (${mode}; holds in ${fmt(100 * result.check_support[check], 0)} % of seed resamples)`;
}

function phantomExpertRow(expert, report) {
  const thesis = expert === "A" ? "higher ρ better; best near 6" : "higher ρ better";
  const cells = [el("th", { scope: "row" }, `Expert ${expert}`), el("td", {}, thesis)];
  for (const mode of ["thesis", "forceskill"]) {
    const optimum = report.modes[mode]?.experts[expert];
    cells.push(el("td", { class: "num", "data-mode": mode }, optimum ? fmt(optimum.optimum_rho, 1) : "—"),
      el("td", {}, optimum ? plateauText(optimum.plateau) : "—"));
  }
  return el("tr", { "data-expert": expert }, cells);
}

function showPhantomReport(report) {
  const modes = Object.values(report.modes);
  $("phantom-banner").textContent = `${report.label}. ${modes[0].trials} simulated trials per settings `
    + `mode (ρ ${modes[0].rhos[0]}–${modes[0].rhos.at(-1)}, ${modes[0].phantom_seeds.length} phantom seeds), `
    + `reference ${report.reference_version}.`;
  const features = Object.keys(report.thesis.correlations);
  for (const head of $("phantom-features").querySelectorAll(".interval-head")) {
    head.textContent = `${fmt(100 * modes[0].interval_level, 0)} % interval of r`;
  }
  fill($("phantom-features").querySelector("tbody"), features.map((name) => phantomFeatureRow(name, report)));
  const experts = Object.keys(modes[0].experts);
  fill($("phantom-experts").querySelector("tbody"), experts.map((expert) => phantomExpertRow(expert, report)));
  const entries = Object.entries(report.modes);
  const failed = entries.flatMap(([mode, result]) => Object.entries(result.checks)
    .filter(([, ok]) => !ok).map(checkText(mode, result)));
  const fragile = entries.flatMap(([mode, result]) => Object.entries(result.checks)
    .filter(([check, ok]) => ok && result.check_support[check] < FIRM_SUPPORT).map(checkText(mode, result)));
  $("phantom-failed").textContent = failed.length
    ? `Not matched: ${failed.join(", ")}.` : "Every checked chapter 6 finding is matched (the phantom is calibrated to them).";
  $("phantom-fragile").textContent = fragile.length
    ? `Matched on these seeds, but not firmly: ${fragile.join(", ")}.` : "";
  $("phantom-view").hidden = false;
}

async function loadPhantomReport() {
  const button = $("phantom-load");
  busy([button], true);
  setStatus($("phantom-status"), "Cutting simulated trials at ρ = 1 … 7 in both settings (about a minute the first time)…", { busy: true });
  try {
    showPhantomReport(await runJob("/robot/phantom-report", { settings: "both" }, $("phantom-status"),
      "Cutting simulated trials at ρ = 1 … 7"));
    setStatus($("phantom-status"), "");
  } catch (error) {
    setStatus($("phantom-status"), `Could not compute the phantom report: ${message(error)}`, { error: true });
  } finally {
    busy([button], false);
  }
}

async function loadExperts() {
  const reference = await api("/reference");
  $("study-reference").textContent = `New studies use the active reference “${reference.name}”`
    + ` (${reference.is_shipped ? "shipped" : "built on this site"}, version ${reference.version.slice(0, 12)}).`;
  const experts = [...new Set(reference.predictors.filter((p) => p.method === "nearest_neighbour").map((p) => p.expert))].sort();
  const group = $("expert-options");
  for (const expert of experts) {
    const option = new Option(`Expert ${expert}`, `expert:${expert}`);
    group.append(option);
  }
}

async function main() {
  me = await requireUser();
  renderHeader(me);
  if (!["admin", "instructor"].includes(me.role)) {
    setStatus($("lab-status"), "The Robot lab is for instructors and admins.", { error: true });
    return;
  }
  $("dmp-form").addEventListener("submit", rollOut);
  $("demo-example").addEventListener("click", addExample);
  $("demo-file").addEventListener("change", uploadCsv);
  $("study-form").addEventListener("submit", runStudy);
  $("expert-sweep").addEventListener("click", expertSweep);
  $("sawing-show").addEventListener("click", showSawing);
  $("phantom-load").addEventListener("click", loadPhantomReport);
  $("medium-form").addEventListener("submit", runMedium);
  $("study-iteration").addEventListener("change", (event) => {
    showIteration(Number(event.target.value)).catch((error) => {
      setStatus($("study-status"), `Could not draw the iteration: ${message(error)}`, { error: true });
    });
  });
  document.addEventListener("click", (event) => {
    const button = event.target.closest("button[data-study]");
    if (button) openStudy(Number(button.dataset.study));
  });
  try {
    await Promise.all([loadDemonstrations(), loadStudies(), loadExperts()]);
    for (const id of ["lab-nav", "dmp-section", "study-section", "medium-section"]) $(id).hidden = false;
    setStatus($("lab-status"), "");
  } catch (error) {
    setStatus($("lab-status"), `Could not load the Robot lab: ${message(error)}`, { error: true });
  }
}

main();
