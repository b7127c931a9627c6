// The live cutting page: start a trial on a scalpel, watch the force, get feedback per incision.
// Samples arrive over /api/v1/live/trials/{id} at display rate; the trace keeps only the last
// WINDOW_S seconds, so memory stays bounded however long the trial runs. Nothing fails silently:
// "Live" turns green only once samples arrive, a silent or wrong port is named in a warning, and
// an empty trial can be discarded, and any stopped one resumed on a port.
import { api, apiAll, ApiError, newestOnly, requireUser, STALE } from "./api.js";
import { el } from "./dom.js";
import { IncisionCards } from "./live-cards.js";
import { TareCoach } from "./live-coach.js";
import { AlarmSound } from "./live-cue.js";
import { ForceMeter } from "./live-meter.js";
import { FeedbackSchedule } from "./live-schedule.js";
import { LiveSocket } from "./live-socket.js";
import { LiveCamera } from "./live-video.js";
import { resumeUploads } from "./tus-upload.js";
import { renderHeader } from "./shell.js";

const WINDOW_S = 10;
const COLORS = { force: "#0072b2", alarm: "#d55e00", band: "rgba(0, 158, 115, 0.16)", gap: "rgba(91, 101, 114, 0.18)" };
const PLOT_CONFIG = { responsive: true, displaylogo: false, displayModeBar: false };
const TICK_FONT = { size: 18 };
const RECEIVED = { nothing: "nothing at all", garbage: "bytes that are not scalpel frames", wrong_protocol: "data in another protocol" };

const state = {
  me: null,
  trial: null,
  session: null,
  socket: null,
  alarm: null, // the subject's alarm (N) or null
  band: null, // the surgeons' range of peak force { low, high, source } or null
  t: [],
  force: [],
  t0: null,
  gaps: [], // [{ x0, x1 }] shaded on the trace, pruned with the window
  gapCount: 0, // gaps shaded so far (for the browser tests)
  breakAt: null, // time of the last sample before a drop: the next samples start a new line
  pendingPeak: -Infinity,
  dirty: false,
  finished: false,
  receiving: false,
  incisionCount: 0,
  lastError: null, // the last `error` message from the server
  generation: 0, // bumps on every (re)start so an old status poll ends
  statusRequest: null, // the status poll's request in flight, awaited before a discard
  messages: 0,
  received: {}, // messages by type (for the browser tests: no `samples` under a withheld schedule)
  schedule: new FeedbackSchedule(undefined), // replaced by the hello's
  lastShown: false, // whether the schedule shows the newest force
  shown: { points: 0, hidden: 0, lowest: null }, // samples the schedule showed or hid (tests)
  pending: [], // incisions whose card the schedule keeps until the trial is complete
  forceAnyway: false, // an instructor chose to see the force on their screen
};
window.forceskillLive = state; // read by the browser tests (points plotted, messages)

const $ = (id) => document.getElementById(id);
const view = {}; // the live view's parts, found once by wireLiveView()

function say(element, message, kind = "") {
  element.hidden = !message;
  element.textContent = message || "";
  element.classList.toggle("error", kind === "error");
}

function explain(error) {
  return error instanceof ApiError ? error.message : "the server cannot be reached";
}

// -- the live view ------------------------------------------------------------------------

// The meter, the sound toggle and the problem banner of the markup, wired once.
function wireLiveView() {
  view.meter = new ForceMeter($("force-meter"));
  view.sound = new AlarmSound($("sound-toggle"));
  view.instrument = $("instrument-info");
  view.problem = $("problem");
  view.problemTitle = $("problem-title");
  view.problemText = $("problem-text");
  view.discard = $("discard-trial");
  view.resume = $("resume-trial");
  view.discard.addEventListener("click", discard);
  view.resume.addEventListener("click", showResume);
  const coach = el("div", { id: "tare-coach", class: "coach", hidden: true });
  $("live").insertBefore(coach, document.querySelector("#live .live-body"));
  view.coach = new TareCoach(coach, requestTare);
  view.camera = new LiveCamera($("camera"));
}

function setConnection(kind, text) {
  const element = $("connection");
  element.classList.toggle("ok", kind === "ok");
  element.classList.toggle("bad", kind === "bad");
  element.classList.toggle("wait", kind === "wait");
  element.querySelector(".text").textContent = text;
}

// Plain words for a stopped or silent session, with what the trainee can do about it.
function showProblem(title, text, actions = true) {
  view.problemTitle.textContent = title;
  view.problemText.textContent = text;
  view.discard.hidden = !actions || state.incisionCount > 0;
  view.resume.hidden = !actions || !state.session || state.session.source === "bridge";
  view.problem.hidden = false;
}

function showInstrument(message) {
  if (!("instrument" in message)) return;
  const { instrument, calibration } = message;
  const parts = [instrument ? `Scalpel ${instrument.serial} · ${instrument.name}` : "Scalpel not identified"];
  if (calibration && !calibration.nominal && calibration.id !== null) {
    parts.push(`calibration #${calibration.id}: ${calibration.sensitivity_counts_per_n.toFixed(1)} counts/N`);
  } else {
    parts.push("no calibration: nominal 3,752 counts/N");
  }
  view.instrument.textContent = parts.join(" · ");
  view.instrument.hidden = false;
}

function configureGuides() {
  view.meter.configure(state.band, state.alarm);
  view.cards.setGuides(state.band, state.alarm);
  state.dirty = true;
  requestAnimationFrame(() => drawTrace(false));
}

// -- setup ----------------------------------------------------------------------------------

async function loadChoices() {
  const subjects = $("subject");
  if (state.me.role === "trainee") {
    if (!state.me.subject_id) {
      say($("setup-status"), "Your account is not linked to a subject yet: ask your instructor.", "error");
      $("start").disabled = true;
      return;
    }
    const mine = await api(`/subjects/${state.me.subject_id}`);
    subjects.add(new Option(`${mine.code} (you)`, mine.id));
    $("goal-setting").hidden = false;
    state.alarm = mine.force_alarm_n;
    await view.camera.consentFor(mine.id);
  } else {
    for (const s of await apiAll("/subjects")) subjects.add(new Option(s.code, s.id));
    $("alarm-setting").hidden = false;
    subjects.addEventListener("change", showAlarmOf);
    await showAlarmOf();
  }
  await loadPorts();
}

// The serial ports (scalpels first, then the emulator, then any other) and the instruments.
async function loadPorts() {
  // Scalpels first, then the emulator, then any other serial port.
  const ports = await api("/ingest/ports");
  const rank = (p) => (p.looks_like_scalpel ? 0 : p.device === "emulator" ? 1 : 2);
  for (const p of [...ports].sort((a, b) => rank(a) - rank(b))) {
    const label = p.device === "emulator" ? "Emulated scalpel (demo, no hardware)" : `${p.device} ${p.description || ""}`;
    $("port").add(new Option(label, p.device));
  }
  if (!ports.length) say($("setup-status"), "No serial port found: plug in the scalpel and reload.", "error");
  const instruments = await api("/instruments");
  for (const i of instruments) $("instrument").add(new Option(`${i.serial} · ${i.name}`, i.id));
}

const newestSubject = newestOnly(); // switching subjects quickly: only the last one's alarm shows

async function showAlarmOf() {
  const subject = await newestSubject(() => api(`/subjects/${$("subject").value}`));
  if (subject === STALE) return;
  await view.camera.consentFor(subject.id);
  state.alarm = subject.force_alarm_n;
  $("alarm").value = subject.force_alarm_n ?? "";
}

async function saveSettings() {
  if (state.me.role === "trainee") return;
  const subjectId = Number($("subject").value);
  const value = $("alarm").value === "" ? null : Number($("alarm").value);
  if (value === state.alarm) return;
  const subject = await api(`/subjects/${subjectId}`, { method: "PATCH", body: { force_alarm_n: value } });
  state.alarm = subject.force_alarm_n;
}

// Start a new trial, or (resuming) a new session on the trial already shown.
async function start(event) {
  event.preventDefault();
  const button = $("start");
  button.disabled = true;
  say($("setup-status"), "Opening the scalpel…");
  const resuming = state.trial !== null;
  let created = null;
  try {
    if (!resuming) {
      await saveSettings();
      const instrument = $("instrument").value ? Number($("instrument").value) : null;
      created = await api("/trials", {
        method: "POST",
        body: { subject_id: Number($("subject").value), instrument_id: instrument, retention_test: $("retention-test").checked },
      });
      state.trial = created;
      await saveGoal(created.id);
    }
    state.session = await api("/ingest/sessions", {
      method: "POST",
      body: { trial_id: state.trial.id, port: $("port").value, protocol: $("protocol").value },
    });
  } catch (error) {
    if (created) await discardQuietly(created);
    say($("setup-status"), `Could not start: ${explain(error)}.`, "error");
    button.disabled = false;
    return;
  }
  say($("setup-status"), "");
  $("incision-target").textContent = state.session.incisions_per_trial;
  if (!resuming) await view.camera.record(state.trial).catch((error) => warn(`The camera could not record: ${explain(error)}.`));
  enterLive();
  view.coach.begin(); // hands off, countdown, tare, then "cut now"
}

// The trainee's goal for the trial just created, if they wrote one (before it records).
async function saveGoal(trialId) {
  if (state.me.role !== "trainee") return;
  const text = $("goal-text").value.trim();
  const peak = $("goal-peak").value;
  if (!text && peak === "") return;
  const target = peak === "" ? {} : { metric: "peak_force", comparison: "below", value: Number(peak) };
  await api(`/progression/trials/${trialId}/goal`, { method: "PUT", body: { text, ...target } });
}

// The trial was created a moment ago for a session that could not open: leave no empty trial.
async function discardQuietly(trial) {
  try {
    await api(`/trials/${trial.id}/discard`, { method: "POST" });
  } catch {
    // the trial stays recording; the trials page lists it and it can be discarded there
  }
  state.trial = null;
}

// A new session (start, resume or watch): a fresh trace, since a new session has a new clock.
function enterLive() {
  state.generation += 1;
  state.finished = false;
  state.receiving = false;
  Object.assign(state, { t: [], force: [], t0: null, gaps: [], breakAt: null });
  $("trial-label").textContent = `· trial ${state.trial.label}`;
  $("setup").hidden = true;
  $("live").hidden = false;
  $("incisions-card").hidden = false;
  $("tare").disabled = $("stop").disabled = !state.session;
  view.problem.hidden = true;
  view.coach.reset();
  if (!view.cards) view.cards = new IncisionCards($("incisions"), state.trial.id);
  configureGuides();
  drawTrace(true);
  if (state.socket) state.socket.close();
  setConnection("wait", "Connecting…");
  state.socket = new LiveSocket(state.trial.id, { open: onOpen, message: onMessage, drop: onDrop, refused: onRefused });
  state.socket.connect();
  pollStatus(state.generation);
}

// After a failure: the same trial, a new session on a port of the trainee's choice.
async function showResume() {
  view.problem.hidden = true;
  if (state.socket) state.socket.close();
  state.finished = true;
  if (state.session && state.session.live !== false) await stopQuietly(state.session);
  if (!$("port").options.length) await loadPorts().catch(() => null);
  $("live").hidden = true;
  $("setup").hidden = false;
  $("subject").disabled = true;
  $("instrument").disabled = true;
  $("start").disabled = false;
  $("start").textContent = `Resume trial ${state.trial.label}`;
  say($("setup-status"), "Choose the scalpel's port and resume: the trial keeps its number and incisions.");
}

// Stop a session that may already have stopped by itself (then the refusal does not matter).
async function stopQuietly(session) {
  await api(`/ingest/sessions/${session.id}/stop`, { method: "POST" }).catch(() => null);
}

async function discard() {
  view.discard.disabled = true;
  // end the status poll first: its next answer would be a 404 once the trial is gone
  state.generation += 1;
  await state.statusRequest?.catch(() => null);
  try {
    if (state.session && state.session.live !== false) await stopQuietly(state.session);
    await api(`/trials/${state.trial.id}/discard`, { method: "POST" });
  } catch (error) {
    view.problemText.textContent = `Could not discard: ${explain(error)}.`;
    view.discard.disabled = false;
    pollStatus(state.generation);
    return;
  }
  const label = state.trial.label;
  state.finished = true;
  if (state.socket) state.socket.close();
  location.assign(`/live?discarded=${encodeURIComponent(label)}`);
}

// -- the socket ------------------------------------------------------------------------------

function onOpen(reconnected) {
  state.receiving = false;
  setConnection("wait", reconnected ? "Reconnected: waiting for data" : "Connected: waiting for data");
}

function onDrop(delayMs) {
  if (state.finished) return;
  state.receiving = false;
  if (state.t.length) state.breakAt = state.t[state.t.length - 1];
  setConnection("bad", `Connection lost: retrying in ${Math.round(delayMs / 100) / 10} s`);
}

// The server closed the socket for good: signed out (4401), or no access to the trial.
function onRefused(code, reason) {
  state.finished = true;
  const signedOut = code === 4401;
  const why = state.lastError || reason;
  setConnection("bad", signedOut ? "Signed out" : "Refused");
  showProblem(
    signedOut ? "Your session has ended" : "The server refused the live view",
    signedOut ? `${why || "session ended"}: log in again to keep watching.` : `${why || `code ${code}`}.`,
    false,
  );
  view.problem.dataset.kind = "refused";
}

// The scalpel streams (force samples, or under a withheld schedule only their count).
function markReceiving() {
  if (state.receiving) return;
  state.receiving = true;
  setConnection("ok", state.socket.reconnects ? "Live (reconnected)" : "Live");
  if (view.problem.dataset.kind === "no_data") view.problem.hidden = true;
  view.coach.ready();
}

function onMessage(message) {
  state.messages += 1;
  state.received[message.type] = (state.received[message.type] || 0) + 1;
  switch (message.type) {
    case "hello":
      onHello(message);
      break;
    case "streaming":
      markReceiving();
      view.camera.sampleArrived(message);
      break;
    case "samples":
      markReceiving();
      view.camera.sampleArrived(message);
      if (state.schedule.live) addSamples(message.t, message.force_n); // none/summary: never drawn
      break;
    case "incision_started":
      view.coach.cutting();
      break;
    case "incision":
      state.incisionCount = Math.max(state.incisionCount, message.index);
      $("incision-count").textContent = state.incisionCount;
      addCard(message, false);
      break;
    case "warning":
      if (message.code === "no_data") noData(message);
      else warn(message.message);
      break;
    case "gap":
      warn(`${message.count} samples lost (${message.reason}); recorded as a gap.`);
      if (state.t.length) state.breakAt = state.t[state.t.length - 1];
      break;
    case "connection":
      setConnection(message.kind === "reconnected" ? "ok" : "bad",
        message.kind === "reconnected" ? "Live (reconnected)" : "Scalpel disconnected");
      break;
    case "error": // the server's reason, just before it closes the socket
      state.lastError = message.message;
      break;
    case "trial_complete":
      say($("live-status"), "All incisions recorded. Fitting the force model…");
      view.camera.finish(); // the upload ends while the model is fitted
      if (state.schedule.kind === "summary") showSummary();
      break;
    case "fitted":
      finish(`/trial?id=${state.trial.id}`);
      break;
    case "fit_failed":
      say($("live-status"), `The trial is recorded but could not be fitted: ${message.message}`, "error");
      break;
    case "ingest_ended":
      if (message.state === "failed" || message.error) sessionFailed(message.error || "the recording failed");
      break;
    default:
      break;
  }
}

function onHello(message) {
  if ("target_band_n" in message) state.band = message.target_band_n;
  if ("force_alarm_n" in message) state.alarm = message.force_alarm_n;
  if (!state.forceAnyway) applySchedule(new FeedbackSchedule(message.feedback));
  showInstrument(message);
  const complete = message.status !== "recording";
  for (const incision of message.incisions) addCard(incision, complete);
  state.incisionCount = Math.max(state.incisionCount, ...message.incisions.map((i) => i.index), 0);
  $("incision-count").textContent = state.incisionCount;
  configureGuides();
}

// The schedule decides what this page draws while the trial records (see live-schedule.js).
function applySchedule(schedule) {
  state.schedule = schedule;
  const notice = $("feedback-schedule");
  notice.textContent = schedule.describe();
  notice.hidden = false;
  document.querySelector("#live .live-body").hidden = !schedule.live; // the meter and the trace
  $("sound-toggle").hidden = !schedule.live;
  $("incisions-card").hidden = !schedule.live;
  // An instructor or admin watching (their socket keeps the force) may show it on their screen.
  $("show-force").hidden = state.me.role === "trainee" || schedule.withheld || schedule.kind === "continuous";
}

function showForceAnyway() {
  state.forceAnyway = true;
  applySchedule(new FeedbackSchedule({ kind: "continuous", shown_incisions: null, band_n: null, retention_test: false }));
  $("feedback-schedule").textContent = "Feedback shown on this screen only (instructor view); the trial keeps its schedule.";
  $("show-force").hidden = true;
  for (const incision of state.pending) view.cards.add(incision);
  state.pending = [];
  configureGuides();
}

// A finished incision's card, if the schedule gives it one now (else kept for the summary).
function addCard(incision, complete) {
  if (complete || state.schedule.showsCard(incision)) view.cards.add(incision);
  else state.pending.push(incision);
}

// Under "summary" the cards come once the trial is complete (their force read from the trial).
function showSummary() {
  $("incisions-card").hidden = false;
  for (const incision of state.pending) view.cards.add(incision);
  state.pending = [];
}

function noData(message) {
  const received = RECEIVED[message.received] || message.received;
  setConnection("bad", `No data from ${message.port}`);
  // the server's words name the port and what arrived; say it here only if they do not
  const text = message.message || "";
  const said = !received || text.includes(received);
  showProblem(`No data from ${message.port}`, said ? text : `${text} Received: ${received}.`.trim());
  view.problem.dataset.kind = "no_data";
}

function sessionFailed(error) {
  if (state.finished) return;
  state.finished = true;
  view.coach.reset();
  if (state.socket) state.socket.close();
  setConnection("bad", "Recording stopped");
  showProblem("Recording stopped", /[.!?]$/.test(error) ? error : `${error}.`);
  view.problem.dataset.kind = "stopped";
}

// -- the trace -------------------------------------------------------------------------------

function addSamples(times, forces) {
  if (!times.length) return;
  if (state.t0 === null) state.t0 = times[0];
  if (state.breakAt !== null) {
    const resumed = times[0] - state.t0;
    if (resumed > state.breakAt) {
      state.gaps.push({ x0: state.breakAt, x1: resumed });
      state.gapCount += 1;
      state.t.push(state.breakAt); // a null point ends the line: the gap shows as a gap
      state.force.push(null);
    }
    state.breakAt = null;
  }
  const next = state.incisionCount + 1; // the incision being cut (or the next one)
  for (let i = 0; i < times.length; i += 1) {
    const shown = state.schedule.showsNow(forces[i], next);
    state.t.push(times[i] - state.t0);
    state.force.push(shown ? forces[i] : null); // a hidden point leaves a gap in the trace
    if (shown && forces[i] > state.pendingPeak) state.pendingPeak = forces[i];
    state.lastShown = shown;
    if (!shown) state.shown.hidden += 1;
    else {
      state.shown.points += 1;
      if (state.shown.lowest === null || forces[i] < state.shown.lowest) state.shown.lowest = forces[i];
    }
  }
  const cutoff = state.t[state.t.length - 1] - WINDOW_S;
  let drop = 0;
  while (drop < state.t.length && state.t[drop] < cutoff) drop += 1;
  if (drop) {
    state.t.splice(0, drop);
    state.force.splice(0, drop);
  }
  state.gaps = state.gaps.filter((g) => g.x1 >= cutoff);
  if (!state.dirty) {
    state.dirty = true;
    requestAnimationFrame(() => drawTrace(false));
  }
}

// A steady vertical scale: at least 0 to 3 N, wider when the force, the band or the alarm needs it.
function forceRange() {
  let low = -0.3;
  let high = Math.max(3, (state.alarm ?? 0) * 1.15, state.band ? state.band.high * 1.15 : 0);
  for (const f of state.force) {
    if (f === null) continue;
    if (f < low) low = f;
    if (f * 1.1 > high) high = f * 1.1;
  }
  return [low, Math.ceil(high * 2) / 2];
}

function traceShapes() {
  const shapes = [];
  if (state.band) {
    shapes.push({ type: "rect", xref: "paper", x0: 0, x1: 1, y0: state.band.low, y1: state.band.high, fillcolor: COLORS.band, line: { width: 0 }, layer: "below" });
  }
  if (state.alarm !== null) {
    shapes.push({ type: "line", xref: "paper", x0: 0, x1: 1, y0: state.alarm, y1: state.alarm, line: { color: COLORS.alarm, dash: "dash", width: 3 } });
  }
  for (const gap of state.gaps) {
    shapes.push({ type: "rect", yref: "paper", x0: gap.x0, x1: gap.x1, y0: 0, y1: 1, fillcolor: COLORS.gap, line: { width: 0 }, layer: "below" });
  }
  return shapes;
}

function drawTrace(first) {
  state.dirty = false;
  const range = forceRange();
  if (state.t.length && state.lastShown) {
    const now = state.force[state.force.length - 1];
    view.meter.scale(range[1]);
    if (view.meter.update(now, state.pendingPeak)) view.sound.beep();
    state.pendingPeak = -Infinity;
  } else if (state.t.length) {
    view.meter.scale(range[1]);
    view.meter.quiet(state.schedule.quietWords);
  } else {
    view.meter.scale(range[1]);
  }
  const end = state.t.length ? state.t[state.t.length - 1] : WINDOW_S;
  const traces = [{ x: state.t, y: state.force, mode: "lines", name: "force", connectgaps: false, line: { color: COLORS.force, width: 3 } }];
  const layout = {
    margin: { l: 80, r: 20, t: 10, b: 70 },
    font: { size: 16 },
    xaxis: { title: { text: "time (s)", font: TICK_FONT }, tickfont: TICK_FONT, range: [Math.max(0, end - WINDOW_S), Math.max(WINDOW_S, end)] },
    yaxis: { title: { text: "force (N)", font: TICK_FONT }, tickfont: TICK_FONT, range },
    shapes: traceShapes(),
    showlegend: false,
    uirevision: "live",
    datarevision: state.messages, // the arrays are updated in place: tell Plotly they changed
  };
  if (first) window.Plotly.newPlot("live-plot", traces, layout, PLOT_CONFIG);
  else window.Plotly.react("live-plot", traces, layout, PLOT_CONFIG);
}

function warn(text) {
  const list = $("warnings");
  list.prepend(el("li", {}, text));
  while (list.children.length > 5) list.lastChild.remove();
}

// -- session status and controls -------------------------------------------------------------

async function pollStatus(generation) {
  while (!state.finished && state.session && generation === state.generation) {
    try {
      state.statusRequest = api(`/ingest/sessions/${state.session.id}`);
      const status = await state.statusRequest;
      if (generation !== state.generation) break;
      state.session = status;
      $("rate").textContent = status.rate_hz ? status.rate_hz.toFixed(0) : "–";
      if (status.nominal_calibration) {
        $("live-subtitle").textContent = "Uncalibrated instrument: forces use the nominal 3,752 counts/N.";
      }
      if (!status.live && (status.state === "failed" || status.state === "stopped")) {
        sessionFailed(status.error || `the recording is ${status.state}`);
      }
    } catch {
      if (!state.receiving) setConnection("bad", "Server unreachable");
    }
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
}

async function finish(url) {
  state.finished = true;
  if (state.socket) state.socket.close();
  if (view.camera.recording) say($("live-status"), "Fitted. Storing the video…");
  await view.camera.finish();
  location.assign(url);
}

// The server applies a tare only at rest; a refusal (409 tare_refused) says why, for the coach.
async function requestTare() {
  try {
    await api(`/ingest/sessions/${state.session.id}/tare`, { method: "POST" });
  } catch (error) {
    throw error instanceof ApiError ? error : new Error(explain(error));
  }
}

async function tare() {
  if (await view.coach.now()) warn("Tare accepted: the next second at rest becomes the new zero.");
}

async function stop() {
  try {
    await api(`/ingest/sessions/${state.session.id}/stop`, { method: "POST" });
    state.finished = true;
    view.coach.reset();
    if (state.socket) state.socket.close();
    setConnection("bad", "Stopped");
    say($("live-status"), "Recording stopped. The incisions so far are stored with the trial.");
    await view.camera.finish();
    if (state.incisionCount === 0) showProblem("Stopped before the first incision", "This trial has no incisions yet.");
  } catch (error) {
    say($("live-status"), `Could not stop: ${explain(error)}.`, "error");
  }
}

// /live?trial=ID watches a trial that is already recording (an instructor beside a trainee,
// or a bridged scalpel): no setup, the same trace, indicators and incision cards.
async function watch(trialId) {
  state.trial = await api(`/trials/${trialId}`);
  const sessions = await api(`/ingest/sessions?trial_id=${trialId}`);
  state.session = sessions.find((s) => s.live) || sessions[sessions.length - 1] || null;
  const subject = await api(`/subjects/${state.trial.subject_id}`);
  state.alarm = subject.force_alarm_n;
  if (state.session) $("incision-target").textContent = state.session.incisions_per_trial;
  enterLive();
}

async function main() {
  state.me = await requireUser();
  renderHeader(state.me);
  wireLiveView();
  $("tare").addEventListener("click", tare);
  $("stop").addEventListener("click", stop);
  $("show-force").addEventListener("click", showForceAnyway);
  $("setup-form").addEventListener("submit", start);
  const query = new URLSearchParams(location.search);
  const watched = query.get("trial");
  if (watched) {
    try {
      await watch(Number(watched));
    } catch (error) {
      say($("setup-status"), `Cannot show trial ${watched}: ${explain(error)}.`, "error");
    }
    return;
  }
  if (query.get("discarded")) say($("setup-status"), `Trial ${query.get("discarded")} discarded: it does not count as an attempt.`);
  // a video this browser was uploading when the page was left: send the rest and end it
  resumeUploads().then((n) => {
    window.forceskillResumed = n; // read by the browser tests
    if (n) view.camera.say(`The video of ${n === 1 ? "a trial" : `${n} trials`} recorded before the page was reloaded is stored.`);
  });
  try {
    await loadChoices();
  } catch (error) {
    say($("setup-status"), `Could not load the setup: ${explain(error)}.`, "error");
  }
}

main();
