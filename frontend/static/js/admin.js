// Admin: users (create, role, deactivate, reset password shown once), API tokens (create shown
// once, list, revoke) and the audit log, page by page.
import { api, ApiError, newestOnly, requireUser, STALE } from "./api.js";
import { el, fill } from "./dom.js";
import { renderHeader } from "./shell.js";

const $ = (id) => document.getElementById(id);
const ROLES = ["trainee", "instructor", "rater", "admin"];
const AUDIT_PAGE_SIZE = 25;
const PASSWORD_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZabcdefghijkmnopqrstuvwxyz23456789";

let me = null;
let users = [];
let auditPage = 1;

function message(error) {
  return error instanceof ApiError ? error.message : "The server cannot be reached; try again.";
}

function when(timestamp) {
  if (!timestamp) return "—";
  const zoned = /[zZ]|[+-]\d\d:?\d\d$/.test(timestamp) ? timestamp : `${timestamp}Z`;
  return new Date(zoned).toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

function show(element, text, { error = false, busy = false } = {}) {
  element.textContent = text;
  element.hidden = !text;
  element.classList.toggle("error", error);
  element.classList.toggle("loading", busy);
}

function randomPassword(length = 16) {
  const values = crypto.getRandomValues(new Uint32Array(length));
  return Array.from(values, (v) => PASSWORD_ALPHABET[v % PASSWORD_ALPHABET.length]).join("");
}

function revealSecret(prefix, label, value) {
  $(`${prefix}-secret-label`).textContent = label;
  $(`${prefix}-secret-value`).textContent = value;
  const box = $(`${prefix}-secret`);
  box.querySelector(".copy-result").textContent = "";
  box.hidden = false;
  box.querySelector("[data-copy]").focus();
}

async function copy(button) {
  const value = $(button.dataset.copy).textContent;
  const result = button.parentElement.querySelector(".copy-result");
  try {
    await navigator.clipboard.writeText(value);
    result.textContent = "Copied.";
  } catch {
    const range = document.createRange();
    range.selectNodeContents($(button.dataset.copy));
    getSelection().removeAllRanges();
    getSelection().addRange(range);
    result.textContent = "Selected: press Ctrl+C (⌘C) to copy.";
  }
}

// ---- users -----------------------------------------------------------------------------

function userRow(user) {
  const self = user.id === me.id;
  const name = user.display_name;
  const options = ROLES.map((r) => el("option", { value: r, selected: r === user.role }, r));
  return el("tr", { "data-user": user.id },
    el("td", {}, name, self ? [" ", el("span", { class: "badge" }, "you")] : null),
    el("td", {}, user.email),
    el("td", {}, el("select", {
      "data-role": true, "aria-label": `Role of ${name}`, disabled: self,
      title: self ? "You cannot change your own role" : null,
    }, options)),
    el("td", {}, el("span", { class: `badge badge-${user.is_active ? "active" : "inactive"}` },
      user.is_active ? "active" : "deactivated")),
    el("td", { class: "date" }, when(user.created_at)),
    el("td", { class: "row-actions" },
      el("button", { type: "button", class: "secondary small", "data-reset": true,
        "aria-label": `Reset the password of ${name}` }, "Reset password"),
      self ? null : [" ", el("button", {
        type: "button", class: `${user.is_active ? "danger" : "secondary"} small`, "data-active": true,
        "aria-label": `${user.is_active ? "Deactivate" : "Reactivate"} ${name}`,
      }, user.is_active ? "Deactivate" : "Reactivate")]));
}

function renderUsers() {
  const table = $("users-table");
  fill(table.querySelector("tbody"), users.map(userRow));
  table.hidden = users.length === 0;
  show($("users-status"), users.length ? "" : "No users yet.");
}

async function loadUsers() {
  show($("users-status"), "Loading users…", { busy: true });
  try {
    users = await api("/users");
    renderUsers();
  } catch (error) {
    show($("users-status"), `Could not load users: ${message(error)}`, { error: true });
  }
}

function replaceUser(updated) {
  users = users.map((u) => (u.id === updated.id ? updated : u));
  renderUsers();
}

async function patchUser(user, body, done) {
  const feedback = $("users-feedback");
  show(feedback, "Saving…", { busy: true });
  try {
    const updated = await api(`/users/${user.id}`, { method: "PATCH", body });
    replaceUser(updated);
    show(feedback, done(updated));
    return updated;
  } catch (error) {
    show(feedback, `Could not change ${user.display_name}: ${message(error)}`, { error: true });
    renderUsers();
    return null;
  }
}

function toggleUserForm(open) {
  $("user-form").hidden = !open;
  $("new-user").setAttribute("aria-expanded", String(open));
  $("user-form-error").hidden = true;
  if (open) $("user-email").focus();
  else $("user-form").reset();
}

async function createUser(event) {
  event.preventDefault();
  const form = event.target;
  const error = $("user-form-error");
  const body = {
    email: form.email.value.trim(),
    display_name: form.display_name.value.trim(),
    role: form.role.value,
    password: form.password.value,
  };
  if (!body.email.includes("@")) return show(error, "Enter the person's email address.", { error: true });
  if (!body.display_name) return show(error, "Enter a display name.", { error: true });
  if (body.password.length < 12) return show(error, "The password needs at least 12 characters.", { error: true });
  const button = $("user-create");
  button.disabled = true;
  button.textContent = "Creating…";
  try {
    const created = await api("/users", { method: "POST", body });
    users = [...users, created];
    renderUsers();
    toggleUserForm(false);
    revealSecret("user", `Account created for ${created.display_name} (${created.email}), role ${created.role}. Their password:`, body.password);
  } catch (err) {
    show(error, message(err), { error: true });
  } finally {
    button.disabled = false;
    button.textContent = "Create user";
  }
}

async function onUsersClick(event) {
  const row = event.target.closest("[data-user]");
  if (!row) return;
  const user = users.find((u) => u.id === Number(row.dataset.user));
  if (event.target.closest("[data-reset]")) {
    if (!confirm(`Reset the password of ${user.display_name}? Their old password stops working.`)) return;
    const password = randomPassword();
    const updated = await patchUser(user, { password }, (u) => `Password of ${u.display_name} reset.`);
    if (updated) revealSecret("user", `New password for ${updated.display_name} (${updated.email}):`, password);
  } else if (event.target.closest("[data-active]")) {
    const activate = !user.is_active;
    if (!activate && !confirm(`Deactivate ${user.display_name}? They are logged out and cannot log in or use their tokens.`)) return;
    await patchUser(user, { is_active: activate },
      (u) => `${u.display_name} ${u.is_active ? "reactivated" : "deactivated"}.`);
  }
}

async function onRoleChange(event) {
  const select = event.target.closest("[data-role]");
  if (!select) return;
  const user = users.find((u) => u.id === Number(select.closest("[data-user]").dataset.user));
  await patchUser(user, { role: select.value }, (u) => `${u.display_name} is now ${u.role}.`);
}

// ---- tokens ----------------------------------------------------------------------------

function tokenRow(token) {
  const owner = users.find((u) => u.id === token.user_id);
  const revoked = token.revoked_at !== null;
  return el("tr", { "data-token": token.id },
    el("td", {}, token.name),
    el("td", {}, owner ? owner.email : `user ${token.user_id}`),
    el("td", {}, el("code", {}, `${token.prefix}…`)),
    el("td", {}, el("span", { class: "scopes" }, token.scopes.map((s) => el("span", { class: "badge" }, s)))),
    el("td", { class: "date" }, when(token.created_at)),
    el("td", { class: "date" }, when(token.last_used_at)),
    el("td", {}, el("span", { class: `badge badge-${revoked ? "revoked" : "active"}` },
      revoked ? `revoked ${when(token.revoked_at)}` : "active")),
    el("td", {}, revoked ? null : el("button", {
      type: "button", class: "danger small", "data-revoke": true, "aria-label": `Revoke token ${token.name}`,
    }, "Revoke")));
}

let tokens = [];

function renderTokens() {
  const table = $("tokens-table");
  fill(table.querySelector("tbody"), [...tokens].reverse().map(tokenRow));
  table.hidden = tokens.length === 0;
  show($("tokens-status"), tokens.length ? "" : "No API tokens yet. Create one above for a bridge, robot or script.");
}

async function loadTokens() {
  show($("tokens-status"), "Loading tokens…", { busy: true });
  try {
    tokens = await api("/tokens");
    renderTokens();
  } catch (error) {
    show($("tokens-status"), `Could not load tokens: ${message(error)}`, { error: true });
  }
}

async function createToken(event) {
  event.preventDefault();
  const form = event.target;
  const error = $("token-form-error");
  const name = form.name.value.trim();
  const scopes = [...form.querySelectorAll('input[name="scope"]:checked')].map((c) => c.value);
  if (!name) return show(error, "Give the token a name that says where it is used.", { error: true });
  if (!scopes.length) return show(error, "Pick at least one scope.", { error: true });
  const button = $("token-create");
  button.disabled = true;
  button.textContent = "Creating…";
  try {
    const { token, ...row } = await api("/tokens", { method: "POST", body: { name, scopes } });
    tokens = [...tokens, row];
    renderTokens();
    error.hidden = true;
    form.name.value = "";
    revealSecret("token", `Token “${row.name}” (${row.scopes.join(", ")}):`, token);
  } catch (err) {
    show(error, message(err), { error: true });
  } finally {
    button.disabled = false;
    button.textContent = "Create token";
  }
}

async function onTokensClick(event) {
  const button = event.target.closest("[data-revoke]");
  if (!button) return;
  const token = tokens.find((t) => t.id === Number(button.closest("[data-token]").dataset.token));
  if (!confirm(`Revoke the token “${token.name}”? Anything using it is refused from now on.`)) return;
  const feedback = $("tokens-feedback");
  button.disabled = true;
  try {
    const revoked = await api(`/tokens/${token.id}`, { method: "DELETE" });
    tokens = tokens.map((t) => (t.id === revoked.id ? revoked : t));
    renderTokens();
    show(feedback, `Token “${revoked.name}” revoked.`);
  } catch (error) {
    show(feedback, `Could not revoke “${token.name}”: ${message(error)}`, { error: true });
    button.disabled = false;
  }
}

// ---- audit log -------------------------------------------------------------------------

function details(entry) {
  return Object.entries(entry.details || {})
    .map(([k, v]) => `${k}=${typeof v === "object" ? JSON.stringify(v) : v}`).join(" ");
}

const newestAudit = newestOnly(); // an older answer arriving after a newer request is dropped

async function loadAudit() {
  const status = $("audit-status");
  show(status, "Loading the audit log…", { busy: true });
  const params = new URLSearchParams({ page: auditPage, page_size: AUDIT_PAGE_SIZE });
  const entity = $("audit-entity").value;
  if (entity) params.set("entity", entity);
  try {
    const result = await newestAudit(() => api(`/audit?${params}`));
    if (result === STALE) return; // another filter or page was asked for meanwhile
    const table = $("audit-table");
    fill(table.querySelector("tbody"), result.items.map((e) => el("tr", {},
      el("td", { class: "date" }, when(e.at)),
      el("td", {}, e.user_email ?? "system"),
      el("td", {}, e.action),
      el("td", {}, e.entity, e.entity_id === null ? null : ` #${e.entity_id}`),
      el("td", { class: "details" }, details(e)))));
    table.hidden = result.items.length === 0;
    show(status, result.total ? "" : "Nothing recorded yet for this filter.");
    const pages = Math.max(1, Math.ceil(result.total / AUDIT_PAGE_SIZE));
    $("audit-page-info").textContent = `Page ${auditPage} of ${pages} · ${result.total} entries`;
    $("audit-prev").disabled = auditPage <= 1;
    $("audit-next").disabled = auditPage >= pages;
  } catch (error) {
    show(status, `Could not load the audit log: ${message(error)}`, { error: true });
  }
}

async function main() {
  me = await requireUser();
  renderHeader(me);
  if (me.role !== "admin") {
    show($("admin-denied"), "The admin page is for administrators. Ask an admin if you need an account changed.", { error: true });
    return;
  }
  $("admin-content").hidden = false;
  $("new-user").addEventListener("click", () => toggleUserForm($("user-form").hidden));
  $("user-cancel").addEventListener("click", () => toggleUserForm(false));
  $("generate-password").addEventListener("click", () => { $("user-password").value = randomPassword(); });
  $("user-form").addEventListener("submit", createUser);
  $("users-table").addEventListener("click", onUsersClick);
  $("users-table").addEventListener("change", onRoleChange);
  $("token-form").addEventListener("submit", createToken);
  $("tokens-table").addEventListener("click", onTokensClick);
  document.querySelectorAll("[data-copy]").forEach((b) => b.addEventListener("click", () => copy(b)));
  $("audit-entity").addEventListener("change", () => { auditPage = 1; loadAudit(); });
  $("audit-refresh").addEventListener("click", loadAudit);
  $("audit-prev").addEventListener("click", () => { auditPage -= 1; loadAudit(); });
  $("audit-next").addEventListener("click", () => { auditPage += 1; loadAudit(); });
  await loadUsers();
  await Promise.all([loadTokens(), loadAudit()]);
}

main();
