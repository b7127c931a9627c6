// The navigation bar shared by every page: links by role, the user, logout.
import { api } from "./api.js";

const LINKS = [
  { href: "/live", label: "Live", roles: ["admin", "instructor", "trainee"] },
  { href: "/trials", label: "Trials", roles: ["admin", "instructor", "trainee"] },
  { href: "/cohort", label: "Cohort", roles: ["admin", "instructor"] },
  { href: "/subject", label: "My progress", roles: ["trainee"] },
  { href: "/instruments", label: "Instruments", roles: ["admin", "instructor"] },
  { href: "/robot", label: "Robot lab", roles: ["admin", "instructor"] },
  { href: "/admin", label: "Admin", roles: ["admin"] },
];

export function renderHeader(me) {
  const header = document.getElementById("site-header");
  header.className = "site-header";
  const nav = LINKS.filter((l) => l.roles.includes(me.role))
    .map((l) => {
      const current = location.pathname === l.href ? ' aria-current="page"' : "";
      return `<a href="${l.href}"${current}>${l.label}</a>`;
    })
    .join("");
  header.innerHTML = `
    <a class="brand" href="/trials">force<span>skill</span></a>
    <nav aria-label="Main">${nav}</nav>
    <div class="user"><span id="user-name"></span> <span class="role-badge"></span>
      <button id="logout" type="button" class="link-button">Log out</button></div>`;
  header.querySelector("#user-name").textContent = me.display_name;
  header.querySelector(".role-badge").textContent = me.role;
  header.querySelector("#logout").addEventListener("click", async () => {
    await api("/auth/logout", { method: "POST" });
    location.assign("/login");
  });
}

export function escapeHtml(text) {
  const div = document.createElement("div");
  div.textContent = text ?? "";
  return div.innerHTML;
}
