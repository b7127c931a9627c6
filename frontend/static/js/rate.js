// The rater's page: their campaigns, then one blinded item at a time (alias, force view, the
// form with its anchors), keyboard only if wished: digits score the highlighted item, arrows
// move, "n" submits and opens the next. Every score change saves a draft; nothing of other
// raters, the consensus or the model ever reaches this page (the API does not send it).
import { api, ApiError, requireUser } from "./api.js";
import { el, fill } from "./dom.js";
import { renderFigure, setStatus, queryId } from "./plots.js";
import { renderHeader } from "./shell.js";

const $ = (id) => document.getElementById(id);
const API_PREFIX = "/api/v1";

let campaign = null;
let current = null; // the queue item shown
let amending = false; // the item shown has a final rating: only an amendment with a reason
let scores = {};
let active = 0;
let saving = Promise.resolve(); // drafts and finals go one after the other, in order

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function items() {
  return campaign.form.items;
}

function showProgress(done, total) {
  $("rate-progress").textContent = `${done} of ${total} rated`;
}

// ---- the form ---------------------------------------------------------------------------

function pointButton(item, value) {
  const anchor = item.anchors.find((a) => a.value === value);
  return el("button", {
    type: "button", class: "point", "data-value": value, "aria-pressed": "false",
    title: anchor ? anchor.text : null,
  }, el("span", { class: "point-value" }, String(value)),
  anchor ? el("span", { class: "point-anchor" }, anchor.text) : null);
}

function buildForm() {
  const rows = items().map((item, index) => el("fieldset", {
    class: "rate-item", "data-key": item.key, "data-index": index,
  },
  el("legend", {}, item.label, " ", el("span", { class: "hint" }, `${item.min}-${item.max}`)),
  el("div", { class: "points", role: "group", "aria-label": item.label },
    Array.from({ length: item.max - item.min + 1 }, (_, k) => pointButton(item, item.min + k)))));
  fill($("rate-items"), rows);
  $("rate-items").addEventListener("click", (event) => {
    const button = event.target.closest("button.point");
    if (!button) return;
    const index = Number(button.closest(".rate-item").dataset.index);
    score(index, Number(button.dataset.value));
  });
}

function paint() {
  for (const row of document.querySelectorAll(".rate-item")) {
    const index = Number(row.dataset.index);
    const value = scores[row.dataset.key];
    row.classList.toggle("active", index === active);
    row.classList.toggle("scored", value !== undefined);
    if (index === active) row.setAttribute("aria-current", "true");
    else row.removeAttribute("aria-current");
    for (const button of row.querySelectorAll("button.point")) {
      button.setAttribute("aria-pressed", String(Number(button.dataset.value) === value));
    }
  }
}

function score(index, value) {
  const item = items()[index];
  if (value < item.min || value > item.max) return;
  scores[item.key] = value;
  active = Math.min(index + 1, items().length - 1);
  paint();
  saveDraft();
}

// ---- saving -----------------------------------------------------------------------------

function post(final) {
  const body = { item: current.item, scores: { ...scores }, final, comment: $("rate-comment").value };
  if (amending) body.reason = $("rate-reason").value;
  return api(`/campaigns/${campaign.id}/ratings`, { method: "POST", body });
}

function saveDraft() {
  if (amending) return saving; // a draft never replaces a final rating
  const item = current.item;
  saving = saving.then(async () => {
    if (!current || current.item !== item) return;
    try {
      await post(false);
      $("rate-saved").textContent = "Draft saved.";
      $("rate-error").hidden = true;
    } catch (error) {
      setStatus($("rate-error"), message(error), "error");
    }
  });
  return saving;
}

async function submit() {
  const missing = items().filter((i) => scores[i.key] === undefined).map((i) => i.label);
  if (missing.length) {
    setStatus($("rate-error"), `Score every item first: ${missing.join(", ")}.`, "error");
    return;
  }
  if (amending && !$("rate-reason").value.trim()) {
    setStatus($("rate-error"), "Give the reason for the amendment first.", "error");
    $("rate-reason").focus();
    return;
  }
  const button = $("rate-submit");
  button.disabled = true;
  saving = saving.then(() => post(true));
  try {
    await saving;
    await loadNext();
  } catch (error) {
    setStatus($("rate-error"), message(error), "error");
    saving = Promise.resolve();
  } finally {
    button.disabled = false;
  }
}

// ---- the queue --------------------------------------------------------------------------

async function show(item) {
  current = item;
  amending = Boolean(item.rating && item.rating.final);
  $("rate-reason-row").hidden = !amending;
  $("rate-reason").value = "";
  $("rate-submit").textContent = amending ? "Amend and next (n)" : "Submit and next (n)";
  scores = { ...(item.rating ? item.rating.scores : {}) };
  active = Math.max(0, items().findIndex((i) => scores[i.key] === undefined));
  $("rate-alias").textContent = item.alias;
  $("rate-comment").value = item.rating ? item.rating.comment : "";
  $("rate-saved").textContent = !item.rating ? ""
    : amending ? `Final rating, revision ${item.rating.revision}.` : "Draft restored.";
  $("rate-error").hidden = true;
  showProgress(item.done, item.total);
  $("rate-item").hidden = false;
  $("rate-item").dataset.item = String(item.item);
  paint();
  showVideo(item.video_url);
  const view = await api(item.force_url.slice(API_PREFIX.length));
  if (current === item) await renderFigure("force-figure", view.force);
}

// The item's video where its trial has one (a campaign-scoped URL, served with byte ranges).
function showVideo(url) {
  const video = $("rate-video");
  video.hidden = !url;
  if (url && video.getAttribute("src") !== url) video.src = url;
  if (!url && video.hasAttribute("src")) {
    video.removeAttribute("src");
    video.load();
  }
}

async function listRated() {
  const rated = (await api(`/campaigns/${campaign.id}/queue`)).filter((e) => e.final);
  fill($("rated-list"), rated.map((e) => el("li", {},
    el("button", { type: "button", class: "link-button", "data-amend": e.item },
      `Amend ${e.alias}`), " ",
    el("span", { class: "hint" }, `revision ${e.revision}`))));
  $("rated-section").hidden = rated.length === 0;
}

async function amend(itemId) {
  try {
    await show(await api(`/campaigns/${campaign.id}/items/${itemId}`));
    $("rate-done").hidden = true;
  } catch (error) {
    setStatus($("rate-error"), message(error), "error");
  }
}

async function loadNext() {
  await listRated();
  const item = await api(`/campaigns/${campaign.id}/next`);
  if (item === null) {
    current = null;
    $("rate-item").hidden = true;
    const { done, total } = (await api(`/campaigns/${campaign.id}`)).my_progress;
    showProgress(done, total);
    setStatus($("rate-done"), `All done: ${done} of ${total} rated. Thank you.`);
    return;
  }
  await show(item);
}

function onKey(event) {
  if (!current || event.ctrlKey || event.metaKey || event.altKey) return;
  const typing = event.target.closest("textarea, input, select");
  if (typing && event.key === "Escape") typing.blur(); // back to the scoring keys
  if (typing) return;
  if (/^[0-9]$/.test(event.key)) {
    event.preventDefault();
    score(active, Number(event.key));
  } else if (event.key === "ArrowDown" || event.key === "ArrowUp") {
    event.preventDefault();
    const step = event.key === "ArrowDown" ? 1 : -1;
    active = Math.min(Math.max(active + step, 0), items().length - 1);
    paint();
  } else if (event.key === "n") {
    event.preventDefault();
    submit();
  }
}

async function listCampaigns() {
  const mine = (await api("/campaigns")).filter((c) => c.my_progress);
  const rows = mine.map((c) => el("li", {},
    el("a", { href: `/rate?campaign=${c.id}` }, c.name), " ",
    el("span", { class: "hint" },
      `${c.my_progress.done} of ${c.my_progress.total} rated · ${c.state}`)));
  fill($("campaign-list"), rows.length ? rows : el("li", { class: "empty" }, "No campaigns to rate."));
  $("campaign-list-section").hidden = false;
}

async function main() {
  const me = await requireUser();
  renderHeader(me);
  const id = queryId("campaign");
  try {
    if (id === null) {
      await listCampaigns();
    } else {
      campaign = await api(`/campaigns/${id}`);
      $("rate-title").textContent = campaign.name;
      buildForm();
      $("rate-form").addEventListener("submit", (event) => {
        event.preventDefault();
        submit();
      });
      $("rate-comment").addEventListener("change", saveDraft);
      $("rated-list").addEventListener("click", (event) => {
        const button = event.target.closest("button[data-amend]");
        if (button) amend(Number(button.dataset.amend));
      });
      document.addEventListener("keydown", onKey);
      await loadNext();
    }
    setStatus($("rate-status"), "");
  } catch (error) {
    setStatus($("rate-status"), message(error), "error");
  }
}

main();
