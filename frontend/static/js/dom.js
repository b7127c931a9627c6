// Building DOM from data without HTML strings: every page creates elements through el(), so a
// value from the API is only ever text (textContent) or an attribute value (setAttribute).

const URL_ATTRIBUTES = new Set(["href", "src", "action", "formaction", "xlink:href", "poster"]);
const SAFE_SCHEMES = new Set(["http:", "https:", "mailto:", "blob:"]);

// A URL attribute may be same-origin relative or http(s)/mailto/blob; never javascript:, data:...
export function safeUrl(value) {
  const text = String(value);
  const parsed = new URL(text, location.origin);
  if (!SAFE_SCHEMES.has(parsed.protocol)) throw new Error(`refused URL scheme ${parsed.protocol}`);
  return text;
}

function setAttribute(element, name, value) {
  if (value === null || value === undefined || value === false) return;
  const key = name.toLowerCase();
  if (key.startsWith("on")) throw new Error(`refused event-handler attribute ${name}`);
  if (key === "style" || key === "srcdoc") throw new Error(`refused attribute ${name}`);
  const text = value === true ? "" : String(value);
  element.setAttribute(name, URL_ATTRIBUTES.has(key) ? safeUrl(text) : text);
}

function appendChildren(element, children) {
  for (const child of children) {
    if (child === null || child === undefined || child === false || child === "") continue;
    if (Array.isArray(child)) appendChildren(element, child);
    else if (child instanceof Node) element.append(child);
    else element.append(document.createTextNode(String(child)));
  }
}

// el("a", { href: "/trial?id=3", class: "x" }, "text", otherNode, [more, nodes]).
// Attributes that are null, undefined or false are left out; true sets an empty attribute.
export function el(tag, attrs = {}, ...children) {
  const element = document.createElement(tag);
  for (const [name, value] of Object.entries(attrs || {})) setAttribute(element, name, value);
  appendChildren(element, children);
  return element;
}

// Replace everything inside `parent` with `children` (nodes, strings as text, arrays).
export function fill(parent, ...children) {
  parent.replaceChildren();
  appendChildren(parent, children);
  return parent;
}
