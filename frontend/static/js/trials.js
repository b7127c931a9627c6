// The trials list: what the user may see, filtered by cohort and date, page by page.
import { api, newestOnly, requireUser, STALE } from "./api.js";
import { el, fill } from "./dom.js";
import { controlsInCells } from "./recordings.js";
import { renderHeader } from "./shell.js";

const PAGE_SIZE = 25;
let page = 1;
const status = document.getElementById("trials-status");
const table = document.getElementById("trials-table");
const newest = newestOnly(); // a filter or page asked for since drops an older answer

// A trial's date; one whose date was never recorded (the reference cohort's) shows the day it
// was added, saying so.
function trialDate(t) {
  return t.performed_on ?? `not recorded (added ${t.created_at.slice(0, 10)})`;
}

function query() {
  const params = new URLSearchParams({ page, page_size: PAGE_SIZE });
  const cohort = document.getElementById("filter-cohort").value;
  const from = document.getElementById("filter-from").value;
  const to = document.getElementById("filter-to").value;
  if (cohort) params.set("cohort_id", cohort);
  if (from) params.set("date_from", from);
  if (to) params.set("date_to", to);
  return params;
}

async function load() {
  status.textContent = "Loading trials…";
  status.hidden = false;
  try {
    const result = await newest(() => api(`/trials?${query()}`));
    if (result === STALE) return;
    const rows = result.items.map((t) => el("tr", { "data-trial": t.id },
      el("td", {}, el("a", { href: `/trial?id=${t.id}` },
        t.poster_url ? el("img", { class: "poster", src: t.poster_url, alt: "", width: 64, loading: "lazy" }) : null,
        t.label)),
      el("td", {}, el("a", { href: `/subject?id=${t.subject_id}` }, t.subject_code)),
      el("td", {}, String(t.attempt)),
      el("td", {}, trialDate(t)),
      el("td", {}, String(t.incision_count)),
      el("td", {}, el("span", { class: `badge badge-${t.status}` }, t.status),
        t.status === "recording" ? el("div", { class: "recording-controls", "data-recording-cell": t.id }) : null),
      el("td", {}, t.calibrated ? "newtons" : "normalised")));
    fill(table.querySelector("tbody"), rows);
    controlsInCells(table, load); // resume, stop or discard the recording trials
    table.hidden = result.items.length === 0;
    if (result.total === 0) {
      status.textContent = "No trials yet. Trials you record or are given access to appear here.";
    } else {
      status.hidden = true;
    }
    const pages = Math.max(1, Math.ceil(result.total / PAGE_SIZE));
    document.getElementById("page-info").textContent = `Page ${page} of ${pages} · ${result.total} trials`;
    document.getElementById("prev-page").disabled = page <= 1;
    document.getElementById("next-page").disabled = page >= pages;
  } catch (error) {
    status.textContent = `Could not load trials: ${error.message}`;
    status.classList.add("error");
  }
}

async function main() {
  const me = await requireUser();
  renderHeader(me);
  const cohorts = await api("/cohorts");
  const select = document.getElementById("filter-cohort");
  for (const c of cohorts) select.add(new Option(c.name, c.id));
  document.getElementById("filters").addEventListener("change", () => { page = 1; load(); });
  document.getElementById("prev-page").addEventListener("click", () => { page -= 1; load(); });
  document.getElementById("next-page").addEventListener("click", () => { page += 1; load(); });
  await load();
}

main();
