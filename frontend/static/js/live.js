// The live cutting page: start a trial on a scalpel, watch the force, get feedback per incision.
// Samples arrive over /api/v1/live/trials/{id} at display rate; the trace keeps only the last
// WINDOW_S seconds, so memory stays bounded however long the trial runs.
import { api, ApiError, requireUser } from "./api.js";
import { escapeHtml, renderHeader } from "./shell.js";

const WINDOW_S = 10;
const COLORS = { force: "#0072b2", alarm: "#d55e00", incision: "#009e73" };
const PLOT_CONFIG = { responsive: true, displaylogo: false, displayModeBar: false };

const state = {
  me: null,
  trial: null,
  session: null,
  socket: null,
  alarm: null,
  t: [],
  force: [],
  t0: null,
  dirty: false,
  finished: false,
  incisionsShown: new Set(),
};
window.forceskillLive = state; // read by the browser tests (points plotted, messages)
state.messages = 0;

const $ = (id) => document.getElementById(id);

function say(element, message, kind = "") {
  element.hidden = !message;
  element.textContent = message || "";
  element.classList.toggle("error", kind === "error");
}

function explain(error) {
  return error instanceof ApiError ? error.message : "the server cannot be reached";
}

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
    state.alarm = mine.force_alarm_n;
  } else {
    const page = await api("/subjects?page_size=500");
    for (const s of page.items) subjects.add(new Option(s.code, s.id));
    $("alarm-setting").hidden = false;
    subjects.addEventListener("change", showAlarmOf);
    await showAlarmOf();
  }
  // Scalpels first, then the emulator, then any other serial port.
  const ports = await api("/ingest/ports");
  const rank = (p) => (p.looks_like_scalpel ? 0 : p.device === "emulator" ? 1 : 2);
  for (const p of [...ports].sort((a, b) => rank(a) - rank(b))) {
    const label = p.device === "emulator" ? "Emulated scalpel (demo, no hardware)" : `${p.device} ${p.description || ""}`;
    $("port").add(new Option(label, p.device));
  }
  if (!ports.length) say($("setup-status"), "No serial port found: plug in the scalpel and reload.", "error");
  const instruments = await api("/instruments");
  for (const i of instruments) {
    const option = new Option(`${i.serial} · ${i.name}`, i.id);
    $("instrument").add(option);
    if (i.serial === "EMU-0001") option.selected = true;
  }
}

async function showAlarmOf() {
  const subject = await api(`/subjects/${$("subject").value}`);
  state.alarm = subject.force_alarm_n;
  $("alarm").value = subject.force_alarm_n ?? "";
}

async function saveAlarm() {
  if (state.me.role === "trainee") return;
  const value = $("alarm").value === "" ? null : Number($("alarm").value);
  if (value === state.alarm) return;
  const subject = await api(`/subjects/${$("subject").value}`, { method: "PATCH", body: { force_alarm_n: value } });
  state.alarm = subject.force_alarm_n;
}

async function start(event) {
  event.preventDefault();
  const button = $("start");
  button.disabled = true;
  say($("setup-status"), "Starting the trial and opening the scalpel…");
  try {
    await saveAlarm();
    const instrument = $("instrument").value ? Number($("instrument").value) : null;
    state.trial = await api("/trials", {
      method: "POST",
      body: { subject_id: Number($("subject").value), instrument_id: instrument },
    });
    state.session = await api("/ingest/sessions", {
      method: "POST",
      body: { trial_id: state.trial.id, port: $("port").value, protocol: $("protocol").value },
    });
    $("incision-target").textContent = state.session.incisions_per_trial;
    $("trial-label").textContent = `· trial ${state.trial.label}`;
    $("setup").hidden = true;
    $("live").hidden = false;
    $("incisions-card").hidden = false;
    drawTrace(true);
    connect();
    pollStatus();
    say($("setup-status"), "");
  } catch (error) {
    say($("setup-status"), `Could not start: ${explain(error)}.`, "error");
    button.disabled = false;
  }
}

function setConnection(kind, text) {
  const element = $("connection");
  element.classList.toggle("ok", kind === "ok");
  element.classList.toggle("bad", kind === "bad");
  element.querySelector(".text").textContent = text;
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const socket = new WebSocket(`${scheme}://${location.host}/api/v1/live/trials/${state.trial.id}`);
  state.socket = socket;
  socket.addEventListener("open", () => setConnection("ok", "Live"));
  socket.addEventListener("message", (event) => onMessage(JSON.parse(event.data)));
  socket.addEventListener("close", () => {
    if (state.finished) return;
    setConnection("bad", "Reconnecting…");
    setTimeout(connect, 1000);
  });
}

function onMessage(message) {
  state.messages += 1;
  switch (message.type) {
    case "hello":
      if (message.incisions.length) showIncisions(message.incisions.length);
      break;
    case "samples":
      addSamples(message.t, message.force_n);
      break;
    case "incision":
      $("incision-count").textContent = message.index;
      showIncisions(message.index);
      break;
    case "warning":
      warn(message.message);
      break;
    case "gap":
      warn(`${message.count} samples lost (${message.reason}); recorded as a gap.`);
      break;
    case "connection":
      setConnection(message.kind === "reconnected" ? "ok" : "bad",
        message.kind === "reconnected" ? "Live (reconnected)" : "Scalpel disconnected");
      break;
    case "trial_complete":
      say($("live-status"), "All incisions recorded. Fitting the force model…");
      break;
    case "fitted":
      finish(`/trial?id=${state.trial.id}`);
      break;
    case "fit_failed":
      say($("live-status"), `The trial is recorded but could not be fitted: ${message.message}`, "error");
      break;
    case "ingest_ended":
      if (message.error) say($("live-status"), `Recording stopped: ${message.error}`, "error");
      break;
    default:
      break;
  }
}

function addSamples(times, forces) {
  if (!times.length) return;
  if (state.t0 === null) state.t0 = times[0];
  for (let i = 0; i < times.length; i += 1) {
    state.t.push(times[i] - state.t0);
    state.force.push(forces[i]);
  }
  const cutoff = state.t[state.t.length - 1] - WINDOW_S;
  let drop = 0;
  while (drop < state.t.length && state.t[drop] < cutoff) drop += 1;
  if (drop) {
    state.t.splice(0, drop);
    state.force.splice(0, drop);
  }
  const now = forces[forces.length - 1];
  $("now-force").textContent = `${now.toFixed(2)} N`;
  const over = state.alarm !== null && Math.max(...forces) > state.alarm;
  const banner = $("alarm-banner");
  if (over) {
    banner.textContent = `Force above the alarm of ${state.alarm} N: ease off.`;
    banner.hidden = false;
  } else if (!banner.hidden && now < state.alarm * 0.9) {
    banner.hidden = true;
  }
  if (!state.dirty) {
    state.dirty = true;
    requestAnimationFrame(() => drawTrace(false));
  }
}

// A steady vertical scale: at least -0.5 to 3 N, wider when the force or the alarm needs it.
function forceRange() {
  let low = -0.5;
  let high = Math.max(3, state.alarm === null ? 0 : state.alarm * 1.15);
  for (const f of state.force) {
    if (f < low) low = f;
    if (f * 1.1 > high) high = f * 1.1;
  }
  return [low, high];
}

function drawTrace(first) {
  state.dirty = false;
  const end = state.t.length ? state.t[state.t.length - 1] : WINDOW_S;
  const traces = [{ x: state.t, y: state.force, mode: "lines", name: "force", line: { color: COLORS.force, width: 2 } }];
  const shapes = state.alarm === null ? [] : [{
    type: "line", xref: "paper", x0: 0, x1: 1, y0: state.alarm, y1: state.alarm,
    line: { color: COLORS.alarm, dash: "dash", width: 2 },
  }];
  const layout = {
    margin: { l: 60, r: 20, t: 10, b: 50 },
    xaxis: { title: { text: "time (s)" }, range: [Math.max(0, end - WINDOW_S), Math.max(WINDOW_S, end)] },
    yaxis: { title: { text: "force (N)" }, range: forceRange() },
    shapes,
    showlegend: false,
    uirevision: "live",
    datarevision: state.messages, // the arrays are updated in place: tell Plotly they changed
  };
  if (first) window.Plotly.newPlot("live-plot", traces, layout, PLOT_CONFIG);
  else window.Plotly.react("live-plot", traces, layout, PLOT_CONFIG);
}

function warn(text) {
  const list = $("warnings");
  const item = document.createElement("li");
  item.textContent = text;
  list.prepend(item);
  while (list.children.length > 5) list.lastChild.remove();
}

// Add a card for every stored incision up to `upTo` that has none yet, in order.
async function showIncisions(upTo) {
  const [incisions, feedback] = await Promise.all([
    api(`/trials/${state.trial.id}/incisions`),
    api(`/trials/${state.trial.id}/incisions/feedback`),
  ]);
  for (const incision of incisions) {
    const fb = feedback.find((f) => f.index === incision.index);
    if (incision.index > upTo || !fb || state.incisionsShown.has(incision.index)) continue;
    state.incisionsShown.add(incision.index);
    addIncisionCard(incision, fb);
  }
}

function addIncisionCard(incision, fb) {
  const index = incision.index;
  const card = document.createElement("article");
  card.className = "incision";
  card.dataset.index = index;
  const id = `incision-plot-${index}`;
  card.innerHTML = `
    <h3>Incision ${index} · ${escapeHtml(incision.side)} cut of excision ${incision.excision_number}</h3>
    <div id="${id}" class="mini-plot" aria-label="force of incision ${index}"></div>
    <dl>
      <dt>Peak</dt><dd>${fb.peak_n === null ? "–" : `${fb.peak_n.toFixed(2)} N`}</dd>
      <dt>Mean</dt><dd>${fb.mean_n === null ? "–" : `${fb.mean_n.toFixed(2)} N`}</dd>
      <dt>Steadiness</dt><dd>${Math.round(fb.steadiness_percentile)}th percentile</dd>
    </dl>`;
  $("incisions").append(card);
  const y = incision.force_n ?? incision.force_normalised;
  const x = y.map((_, k) => k / incision.sample_rate_hz);
  window.Plotly.newPlot(id, [{ x, y, mode: "lines", line: { color: COLORS.incision } }], {
    margin: { l: 40, r: 8, t: 4, b: 32 },
    xaxis: { title: { text: "time (s)", font: { size: 10 } } },
    yaxis: { title: { text: incision.force_n ? "force (N)" : "force (norm.)", font: { size: 10 } } },
    showlegend: false,
  }, PLOT_CONFIG);
}

async function pollStatus() {
  while (!state.finished && state.session) {
    try {
      const status = await api(`/ingest/sessions/${state.session.id}`);
      $("rate").textContent = status.rate_hz ? status.rate_hz.toFixed(0) : "–";
      if (status.nominal_calibration) {
        $("live-subtitle").textContent = "Uncalibrated instrument: forces use the nominal 3,752 counts/N.";
      }
      if (!status.live && status.state !== "running" && !state.finished) {
        setConnection("bad", `Recording ${status.state}`);
        if (status.error) say($("live-status"), `Recording stopped: ${status.error}`, "error");
      }
    } catch (error) {
      setConnection("bad", "Server unreachable");
    }
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
}

function finish(url) {
  state.finished = true;
  if (state.socket) state.socket.close();
  location.assign(url);
}

async function tare() {
  try {
    await api(`/ingest/sessions/${state.session.id}/tare`, { method: "POST" });
    warn("Tared: the current force is the new zero.");
  } catch (error) {
    warn(`Tare failed: ${explain(error)}.`);
  }
}

async function stop() {
  try {
    await api(`/ingest/sessions/${state.session.id}/stop`, { method: "POST" });
    state.finished = true;
    if (state.socket) state.socket.close();
    setConnection("bad", "Stopped");
    say($("live-status"), "Recording stopped. The incisions so far are stored with the trial.");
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
  $("trial-label").textContent = `· trial ${state.trial.label}`;
  if (state.session) $("incision-target").textContent = state.session.incisions_per_trial;
  $("tare").disabled = $("stop").disabled = !state.session;
  $("setup").hidden = true;
  $("live").hidden = false;
  $("incisions-card").hidden = false;
  drawTrace(true);
  connect();
  pollStatus();
}

async function main() {
  state.me = await requireUser();
  renderHeader(state.me);
  const watched = new URLSearchParams(location.search).get("trial");
  if (watched) {
    try {
      await watch(Number(watched));
    } catch (error) {
      say($("setup-status"), `Cannot show trial ${watched}: ${explain(error)}.`, "error");
    }
    $("tare").addEventListener("click", tare);
    $("stop").addEventListener("click", stop);
    return;
  }
  try {
    await loadChoices();
  } catch (error) {
    say($("setup-status"), `Could not load the setup: ${explain(error)}.`, "error");
  }
  $("setup-form").addEventListener("submit", start);
  $("tare").addEventListener("click", tare);
  $("stop").addEventListener("click", stop);
}

main();
