// Admin: which account rates as which expert. Link an instructor (or admin) to an expert, or
// unlink it (PUT/DELETE /experts/{id}/link); the expert's ratings stay either way.
import { api, ApiError, requireUser } from "./api.js";
import { el, fill } from "./dom.js";

const $ = (id) => document.getElementById(id);

let experts = [];
let raters = [];
let links = new Map();

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function show(element, text, { error = false, busy = false } = {}) {
  element.textContent = text;
  element.hidden = !text;
  element.classList.toggle("error", error);
  element.classList.toggle("loading", busy);
}

function raterOptions(expert) {
  const current = links.get(expert.id);
  return [
    el("option", { value: "", selected: !current }, "nobody"),
    ...raters.map((u) => el("option", { value: String(u.id), selected: current && current.user_id === u.id },
      `${u.display_name} (${u.email})`)),
  ];
}

function expertRow(expert) {
  const linked = links.get(expert.id);
  return el("tr", { "data-expert": expert.id },
    el("th", { scope: "row" }, expert.code),
    el("td", {}, expert.name),
    el("td", {}, `0-${expert.scale_max}`),
    el("td", {}, el("select", { "data-rater": true, "aria-label": `Account that rates as expert ${expert.code}` },
      raterOptions(expert))),
    el("td", { class: "row-actions" },
      el("button", { type: "button", class: "secondary small", "data-save": true,
        "aria-label": `Save who rates as expert ${expert.code}` }, "Save"),
      linked ? [" ", el("span", { class: "hint" }, `linked: ${linked.user_email}`)] : null));
}

function render() {
  const table = $("experts-table");
  fill(table.querySelector("tbody"), experts.map(expertRow));
  table.hidden = experts.length === 0;
  show($("experts-status"), experts.length ? "" : "No experts yet.");
}

async function load() {
  show($("experts-status"), "Loading experts…", { busy: true });
  try {
    const [all, users, current] = await Promise.all([api("/experts"), api("/users"), api("/expert-links")]);
    experts = all;
    raters = users.filter((u) => u.is_active && u.role !== "trainee");
    links = new Map(current.map((l) => [l.expert_id, l]));
    render();
  } catch (error) {
    show($("experts-status"), `Could not load experts: ${message(error)}`, { error: true });
  }
}

async function saveLink(expert, userId) {
  const feedback = $("experts-feedback");
  show(feedback, "Saving…", { busy: true });
  try {
    if (userId) {
      const link = await api(`/experts/${expert.id}/link`, { method: "PUT", body: { user_id: userId } });
      links.set(expert.id, link);
      show(feedback, `${link.user_display_name} now rates as expert ${expert.code}.`);
    } else if (links.has(expert.id)) {
      await api(`/experts/${expert.id}/link`, { method: "DELETE" });
      links.delete(expert.id);
      show(feedback, `Nobody rates as expert ${expert.code} now; its ratings stay.`);
    } else {
      show(feedback, `Nobody rates as expert ${expert.code}.`);
    }
  } catch (error) {
    show(feedback, `Could not change expert ${expert.code}: ${message(error)}`, { error: true });
  }
  render();
}

function onClick(event) {
  if (!event.target.closest("[data-save]")) return;
  const row = event.target.closest("[data-expert]");
  const expert = experts.find((e) => e.id === Number(row.dataset.expert));
  const value = row.querySelector("[data-rater]").value;
  saveLink(expert, value ? Number(value) : null);
}

async function main() {
  const me = await requireUser();
  if (me.role !== "admin") return;
  $("experts-table").addEventListener("click", onClick);
  await load();
}

main();
