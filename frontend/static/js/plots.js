// Rendering the server's plotly figures (window.Plotly from /vendor/plotly.min.js, offline),
// with loading, empty and error states shared by the report pages.
import { ApiError } from "./api.js";
import { el, fill } from "./dom.js";

const CONFIG = {
  responsive: true,
  displaylogo: false,
  modeBarButtonsToRemove: ["select2d", "lasso2d", "autoScale2d"],
  toImageButtonOptions: { format: "png", scale: 2 },
};

// Draw `figure` (a figure dict from /api/v1/figures/...) into the element with id `id`.
export async function renderFigure(id, figure) {
  const element = document.getElementById(id);
  if (!element) return null;
  const card = element.closest(".figure-card");
  if (!figure) {
    element.replaceChildren();
    if (card) card.hidden = true;
    return null;
  }
  if (card) card.hidden = false;
  element.classList.remove("loading");
  element.replaceChildren();
  // The card's heading names the figure on the page; the figure JSON keeps its own title
  // for use elsewhere (exports, the API).
  const layout = { ...figure.layout, title: { text: "" } };
  layout.margin = { ...(layout.margin || {}), t: 24 };
  await window.Plotly.newPlot(element, figure.data, layout, CONFIG);
  element.dataset.rendered = "true";
  return element;
}

// Show a figure slot as deliberately empty, with a sentence saying why.
export function emptyFigure(id, message) {
  const element = document.getElementById(id);
  if (!element) return;
  element.classList.remove("loading");
  fill(element, el("p", { class: "empty-state" }, message));
}

// A message a person can act on for a failed report request.
export function explainError(error, what) {
  if (error instanceof ApiError) {
    if (error.status === 401) return `Your session has ended: log in again to see this ${what}.`;
    if (error.status === 403) return `You do not have access to this ${what} (${error.message}).`;
    if (error.status === 404) return `This ${what} does not exist (${error.message}).`;
    if (error.status === 422) return `This ${what} cannot be shown: ${error.message}.`;
    return `Could not load the ${what}: ${error.message}.`;
  }
  return `Could not load the ${what}: the server cannot be reached.`;
}

export function setStatus(element, message, kind = "") {
  element.hidden = !message;
  element.textContent = message || "";
  element.classList.toggle("error", kind === "error");
  element.classList.toggle("busy", kind === "busy");
}

// Plotly figures follow their container: redraw at print width and back.
export function keepFiguresFitted() {
  const resize = () => {
    for (const element of document.querySelectorAll(".figure[data-rendered]")) {
      window.Plotly.Plots.resize(element);
    }
  };
  window.addEventListener("beforeprint", resize);
  window.addEventListener("afterprint", resize);
}

export function formatNumber(value, digits = 2) {
  if (value === null || value === undefined || Number.isNaN(value)) return "—";
  return Number(value).toFixed(digits);
}

export function queryId(name = "id") {
  const raw = new URLSearchParams(location.search).get(name);
  return raw && /^\d+$/.test(raw) ? Number(raw) : null;
}
