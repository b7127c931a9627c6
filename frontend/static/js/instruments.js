// Instruments: each scalpel with its calibrations, a new instrument, and the guided load test
// (plan -> readings step by step, typed or simulated -> fit -> plot).
import { api, ApiError, newestOnly, requireUser, STALE } from "./api.js";
import { el, fill } from "./dom.js";
import { renderHeader } from "./shell.js";

const $ = (id) => document.getElementById(id);
const SOURCE_LABEL = { operator: "Load test", simulated: "Simulated", manual: "Typed in" };

let me = null;
let instruments = [];
// The load test in progress: the instrument, the plan, the readings per step.
let run = null;

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function utc(timestamp) {
  // Stored times are UTC; some backends return them without the zone designator.
  return new Date(/[zZ]|[+-]\d\d:?\d\d$/.test(timestamp) ? timestamp : `${timestamp}Z`);
}

function when(timestamp) {
  return utc(timestamp).toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

function fmt(value, digits = 2) {
  if (value === null || value === undefined) return "—";
  return Number(value).toLocaleString(undefined, { minimumFractionDigits: digits, maximumFractionDigits: digits });
}

function grams(kg) {
  return fmt(kg * 1000, Number.isInteger(Math.round(kg * 1e6) / 1e3) ? 0 : 1);
}

function setStatus(element, text, { error = false, busy = false } = {}) {
  element.textContent = text;
  element.hidden = !text;
  element.classList.toggle("error", error);
  element.classList.toggle("loading", busy);
}

// ---- the instrument list ---------------------------------------------------------------

function calibrationRows(instrument) {
  const newest = instrument.calibrations.at(-1);
  return [...instrument.calibrations].reverse().map((c) => el("tr", {},
    el("td", { class: "date" }, when(c.created_at),
      c === newest ? [" ", el("span", { class: "badge badge-fitted" }, "in use")] : null),
    el("td", {}, el("span", { class: `badge source-${c.source}` }, SOURCE_LABEL[c.source])),
    el("td", { class: "num" }, fmt(c.sensitivity_counts_per_n, 1)),
    el("td", { class: "num" }, fmt(c.offset_counts, 1)),
    el("td", { class: "num" }, fmt(c.nonlinearity_pct_fs)),
    el("td", { class: "num" }, fmt(c.hysteresis_pct_fs)),
    el("td", { class: "num" }, fmt(c.accuracy_pct_fs)),
    el("td", { class: "num" }, fmt(c.full_scale_n)),
    el("td", {}, c.source === "manual" ? null : el("button", {
      type: "button", class: "link-button", "data-plot": c.id,
      "aria-label": `Plot the load test of ${when(c.created_at)}`,
    }, "Plot"))));
}

function columnHead(label, unit) {
  return el("th", { scope: "col", class: "num" }, `${label} `, el("span", { class: "unit" }, unit));
}

function calibrationTable(instrument) {
  return el("div", { class: "table-scroll" }, el("table", { class: "data-table calibrations" },
    el("caption", { class: "visually-hidden" }, `Calibrations of ${instrument.name}`),
    el("thead", {}, el("tr", {},
      el("th", { scope: "col" }, "Date"), el("th", { scope: "col" }, "Source"),
      columnHead("Sensitivity", "counts/N"), columnHead("Offset", "counts"),
      columnHead("Non-linearity", "% FS"), columnHead("Hysteresis", "% FS"),
      columnHead("Accuracy", "% FS"), columnHead("Full scale", "N"),
      el("th", { scope: "col" }, el("span", { class: "visually-hidden" }, "Plot")))),
    el("tbody", {}, calibrationRows(instrument))));
}

function instrumentCard(instrument) {
  const canCalibrate = me.role !== "trainee";
  const body = instrument.calibrations.length
    ? calibrationTable(instrument)
    : el("p", { class: "empty" }, "No calibration yet. ",
      canCalibrate ? "Run a load test to convert this scalpel's counts to newtons." : null);
  return el("article", {
    class: "card", "data-instrument": instrument.id, "aria-labelledby": `instrument-${instrument.id}`,
  },
  el("div", { class: "card-head" },
    el("div", {},
      el("h2", { id: `instrument-${instrument.id}` }, instrument.name),
      el("p", { class: "meta" }, "Serial ", el("strong", {}, instrument.serial),
        instrument.description ? ` · ${instrument.description}` : null)),
    canCalibrate
      ? el("button", { type: "button", class: "primary", "data-load-test": instrument.id }, "Run load test")
      : null),
  body);
}

async function loadInstruments() {
  const status = $("instruments-status");
  setStatus(status, "Loading instruments…", { busy: true });
  try {
    instruments = await api("/instruments");
  } catch (error) {
    setStatus(status, `Could not load instruments: ${message(error)}`, { error: true });
    return;
  }
  renderInstruments();
}

function renderInstruments() {
  fill($("instrument-list"), instruments.map(instrumentCard));
  setStatus($("instruments-status"), instruments.length ? "" : me.role === "trainee"
    ? "No instruments yet."
    : "No instruments yet. Create one with “New instrument”, then run its load test.");
}

// ---- creating an instrument ------------------------------------------------------------

function toggleInstrumentForm(open) {
  const form = $("instrument-form");
  form.hidden = !open;
  $("new-instrument").setAttribute("aria-expanded", String(open));
  if (open) $("instrument-serial").focus();
  else form.reset();
  $("instrument-form-error").hidden = true;
}

async function createInstrument(event) {
  event.preventDefault();
  const form = event.target;
  const error = $("instrument-form-error");
  const serial = form.serial.value.trim();
  const name = form.name.value.trim();
  if (!serial || !name) {
    setStatus(error, "Give the instrument a serial number and a name.", { error: true });
    (serial ? form.name : form.serial).focus();
    return;
  }
  const button = $("instrument-create");
  button.disabled = true;
  button.textContent = "Creating…";
  try {
    const created = await api("/instruments", {
      method: "POST",
      body: { serial, name, description: form.description.value.trim() },
    });
    toggleInstrumentForm(false);
    instruments = [...instruments, created].sort((x, y) => x.serial.localeCompare(y.serial));
    renderInstruments();
    document.querySelector(`[data-instrument="${created.id}"] h2`)?.scrollIntoView({ block: "center" });
  } catch (err) {
    setStatus(error, message(err), { error: true });
  } finally {
    button.disabled = false;
    button.textContent = "Create instrument";
  }
}

// ---- plots -----------------------------------------------------------------------------

async function drawFigure(container, figure) {
  container.hidden = false;
  await window.Plotly.react(container, figure.data, figure.layout, {
    responsive: true, displaylogo: false, modeBarButtonsToRemove: ["lasso2d", "select2d"],
  });
}

function openPlotPanel(instrument) {
  const panel = $("plot-panel");
  panel.hidden = false;
  $("plot-title").textContent = `${instrument.name}: sensitivity, non-linearity and hysteresis`;
  panel.scrollIntoView({ block: "start" });
}

const newestPlot = newestOnly(); // opening another stored plot drops the older one's answer

async function showStoredPlot(instrumentId, calibrationId) {
  const instrument = instruments.find((i) => i.id === instrumentId);
  const status = $("plot-status");
  const container = $("calibration-plot");
  openPlotPanel(instrument);
  container.hidden = true;
  setStatus(status, "Loading the plot…", { busy: true });
  try {
    const stored = await newestPlot(() => api(`/instruments/${instrumentId}/calibrations/${calibrationId}/load-test`));
    if (stored === STALE) return;
    setStatus(status, "");
    await drawFigure(container, stored.figure);
  } catch (error) {
    setStatus(status, `Could not load the plot: ${message(error)}`, { error: true });
  }
}

// ---- the guided load test --------------------------------------------------------------

function openLoadTest(instrumentId) {
  const instrument = instruments.find((i) => i.id === instrumentId);
  run = { instrument, plan: null, recorded: [], index: 0, simulated: null };
  $("load-test-title").textContent = `Load test: ${instrument.name} (${instrument.serial})`;
  $("load-test").hidden = false;
  $("plan-form").hidden = false;
  $("stepper").hidden = true;
  $("result").hidden = true;
  $("plan-error").hidden = true;
  $("load-test").scrollIntoView({ block: "start" });
  $("plan-masses").focus();
}

function closeLoadTest() {
  $("load-test").hidden = true;
  run = null;
}

function planQuery() {
  const text = $("plan-masses").value.trim();
  const tokens = text.split(/[\s,;]+/).filter(Boolean);
  const bad = tokens.find((t) => !Number.isFinite(Number(t)) || Number(t) < 0);
  if (bad !== undefined) throw new Error(`“${bad}” is not a mass in grams.`);
  if (tokens.length < 2) throw new Error("Give at least two masses, for example 100, 200, 300.");
  const params = new URLSearchParams();
  for (const t of tokens) params.append("masses_kg", String(Number(t) / 1000));
  params.set("readings_per_step", $("plan-readings").value || "10");
  params.set("unload", String($("plan-unload").checked));
  return params;
}

async function startLoadTest(event) {
  event.preventDefault();
  const error = $("plan-error");
  const button = $("plan-start");
  let params;
  try {
    params = planQuery();
  } catch (err) {
    setStatus(error, err.message, { error: true });
    return;
  }
  button.disabled = true;
  button.textContent = "Planning…";
  try {
    run.plan = await api(`/instruments/load-test/plan?${params}`);
    run.params = params;
    run.recorded = run.plan.steps.map(() => null);
    run.index = 0;
    error.hidden = true;
    $("plan-form").hidden = true;
    $("stepper").hidden = false;
    $("result").hidden = true;
    showStep();
  } catch (err) {
    setStatus(error, message(err), { error: true });
  } finally {
    button.disabled = false;
    button.textContent = "Start load test";
  }
}

function parseReadings(text) {
  const tokens = text.split(/[\s,;]+/).filter(Boolean);
  const bad = tokens.find((t) => !Number.isFinite(Number(t)));
  if (bad !== undefined) throw new Error(`“${bad}” is not a number of counts.`);
  return tokens.map(Number);
}

function instruction(index) {
  const step = run.plan.steps[index];
  const before = index === 0 ? 0 : run.plan.steps[index - 1].mass_kg;
  const change = step.mass_kg - before;
  if (index === 0) return step.mass_kg === 0 ? "Leave the blade unloaded" : `Put ${grams(step.mass_kg)} g on the blade`;
  if (change > 0) return `Add ${grams(change)} g`;
  if (change < 0) return `Remove ${grams(-change)} g`;
  return "Keep the same mass on the blade";
}

function showStep() {
  const { plan, index, recorded } = run;
  const total = plan.steps.length;
  const done = recorded.filter(Boolean).length;
  $("step-progress").max = total;
  $("step-progress").value = done;
  const complete = done === total;
  $("fit").disabled = !complete;
  $("step-card").hidden = index >= total;
  $("step-counter").textContent = complete
    ? `All ${total} steps recorded: fit the calibration.`
    : `Step ${index + 1} of ${total}`;
  renderRecorded();
  if (index >= total) {
    $("fit").focus();
    return;
  }
  const step = plan.steps[index];
  $("step-direction").textContent = step.direction === "loading" ? "Loading" : "Unloading";
  $("step-direction").className = `step-direction ${step.direction}`;
  $("step-instruction").textContent = instruction(index);
  $("step-detail").textContent = `The blade now carries ${grams(step.mass_kg)} g (${fmt(step.load_n, 3)} N). `
    + `Wait until the reading settles, then take ${step.readings_needed} readings.`;
  const existing = recorded[index];
  $("step-readings").value = existing ? existing.readings.join(" ") : "";
  $("step-readings").dataset.simulated = existing?.simulated ? "true" : "";
  $("step-back").disabled = index === 0;
  $("step-error").hidden = true;
  updateCount();
  $("step-readings").focus();
}

function updateCount() {
  const step = run.plan.steps[run.index];
  if (!step) return;
  let count;
  try {
    count = parseReadings($("step-readings").value).length;
  } catch {
    count = NaN;
  }
  $("step-readings-count").textContent = Number.isNaN(count)
    ? "Only numbers, please."
    : `${count} of ${step.readings_needed} readings`;
}

function recordedRow(r, i) {
  const step = run.plan.steps[i];
  const mean = r.readings.reduce((a, b) => a + b, 0) / r.readings.length;
  const sd = Math.sqrt(r.readings.reduce((a, b) => a + (b - mean) ** 2, 0) / (r.readings.length - 1));
  return el("tr", { class: i === run.index ? "current" : null },
    el("td", {}, String(i + 1)), el("td", {}, step.direction),
    el("td", { class: "num" }, grams(step.mass_kg)), el("td", { class: "num" }, fmt(step.load_n, 3)),
    el("td", { class: "num" }, fmt(mean, 1)), el("td", { class: "num" }, fmt(sd, 1)),
    el("td", {}, r.simulated ? el("span", { class: "badge source-simulated" }, "Simulated") : "Typed in"));
}

function renderRecorded() {
  const rows = run.recorded.map((r, i) => (r ? recordedRow(r, i) : null)).filter(Boolean);
  fill($("steps-table").querySelector("tbody"), rows);
  $("steps-table").hidden = rows.length === 0;
  $("simulated-banner").hidden = !run.recorded.some((r) => r?.simulated);
}

function recordStep() {
  const step = run.plan.steps[run.index];
  const error = $("step-error");
  let readings;
  try {
    readings = parseReadings($("step-readings").value);
  } catch (err) {
    setStatus(error, err.message, { error: true });
    return;
  }
  if (readings.length !== step.readings_needed) {
    setStatus(error, `This step needs exactly ${step.readings_needed} readings; you gave ${readings.length}.`, { error: true });
    return;
  }
  const simulated = $("step-readings").dataset.simulated === "true";
  run.recorded[run.index] = { readings, simulated };
  run.index = run.recorded.findIndex((r) => !r);
  if (run.index === -1) run.index = run.plan.steps.length;
  showStep();
}

async function simulatedReadings() {
  if (run.simulated) return run.simulated;
  const params = new URLSearchParams(run.params);
  params.set("seed", String(Math.floor(Math.random() * 2 ** 31)));
  const result = await api(`/instruments/load-test/simulated?${params}`);
  run.simulated = result.readings;
  return run.simulated;
}

async function simulate(all) {
  const buttons = [$("step-simulate"), $("simulate-rest")];
  buttons.forEach((b) => { b.disabled = true; });
  const error = $("step-error");
  setStatus(error, "");
  try {
    const readings = await simulatedReadings();
    if (all) {
      run.plan.steps.forEach((_, i) => {
        if (!run.recorded[i]) run.recorded[i] = { readings: readings[i].readings, simulated: true };
      });
      run.index = run.plan.steps.length;
      showStep();
    } else {
      $("step-readings").value = readings[run.index].readings.map((r) => r.toFixed(1)).join(" ");
      $("step-readings").dataset.simulated = "true";
      updateCount();
      $("simulated-banner").hidden = false;
      $("step-record").focus();
    }
  } catch (err) {
    setStatus(error, `Could not simulate readings: ${message(err)}`, { error: true });
  } finally {
    buttons.forEach((b) => { b.disabled = false; });
  }
}

function metric(label, value, unit) {
  return el("div", {}, el("dt", {}, label),
    el("dd", {}, el("span", { class: "value" }, value), " ", el("span", { class: "unit" }, unit)));
}

async function fit() {
  const button = $("fit");
  const status = $("fit-status");
  button.disabled = true;
  setStatus(status, "Fitting…", { busy: true });
  const simulated = run.recorded.some((r) => r.simulated);
  const body = {
    masses_kg: run.plan.masses_kg,
    readings_per_step: run.plan.readings_per_step,
    unload: run.plan.unload,
    source: simulated ? "simulated" : "operator",
    steps: run.plan.steps.map((s, i) => ({
      mass_kg: s.mass_kg, direction: s.direction, readings: run.recorded[i].readings,
    })),
  };
  try {
    const result = await api(`/instruments/${run.instrument.id}/load-tests`, { method: "POST", body });
    setStatus(status, simulated ? "Stored as a simulated calibration." : "Stored: later trials on this scalpel use it.");
    const report = result.report;
    fill($("result-metrics"),
      metric("Sensitivity", fmt(result.sensitivity_counts_per_n, 1), "counts/N"),
      metric("Offset", fmt(result.offset_counts, 1), "counts"),
      metric("Non-linearity", fmt(report.nonlinearity_pct_fs), "% FS"),
      metric("Hysteresis", fmt(report.hysteresis_pct_fs), "% FS"),
      metric("Accuracy", fmt(report.accuracy_pct_fs), "% FS"),
      metric("RMS error", fmt(report.rms_error_n, 3), "N"),
      metric("Full scale", fmt(report.full_scale_n, 2), "N"),
      metric("Readings", String(report.n_readings), ""),
    );
    $("result").hidden = false;
    $("stepper").hidden = true;
    // The response is the stored row with its plot: show both without another request.
    const { report: _report, figure, ...row } = result;
    run.instrument.calibrations = [...run.instrument.calibrations, row];
    renderInstruments();
    openPlotPanel(run.instrument);
    setStatus($("plot-status"), "");
    await drawFigure($("calibration-plot"), figure);
  } catch (err) {
    setStatus(status, `Could not fit: ${message(err)}`, { error: true });
    button.disabled = false;
  }
}

async function main() {
  me = await requireUser();
  renderHeader(me);
  if (me.role === "trainee") $("new-instrument").hidden = true;
  $("new-instrument").addEventListener("click", () => toggleInstrumentForm($("instrument-form").hidden));
  $("instrument-cancel").addEventListener("click", () => toggleInstrumentForm(false));
  $("instrument-form").addEventListener("submit", createInstrument);
  $("instrument-list").addEventListener("click", (event) => {
    const start = event.target.closest("[data-load-test]");
    if (start) openLoadTest(Number(start.dataset.loadTest));
    const plot = event.target.closest("[data-plot]");
    if (plot) showStoredPlot(Number(plot.closest("[data-instrument]").dataset.instrument), Number(plot.dataset.plot));
  });
  $("load-test-close").addEventListener("click", closeLoadTest);
  $("plot-close").addEventListener("click", () => { $("plot-panel").hidden = true; });
  $("plan-form").addEventListener("submit", startLoadTest);
  $("step-readings").addEventListener("input", () => {
    $("step-readings").dataset.simulated = "";
    updateCount();
  });
  $("step-record").addEventListener("click", recordStep);
  $("step-readings").addEventListener("keydown", (event) => {
    if (event.key === "Enter" && (event.ctrlKey || event.metaKey)) recordStep();
  });
  $("step-back").addEventListener("click", () => {
    run.index = Math.max(0, Math.min(run.index, run.plan.steps.length) - 1);
    showStep();
  });
  $("step-simulate").addEventListener("click", () => simulate(false));
  $("simulate-rest").addEventListener("click", () => simulate(true));
  $("fit").addEventListener("click", fit);
  await loadInstruments();
}

main();
