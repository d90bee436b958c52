// `#/users` (admins): the accounts (ACCESS.md): list, add (name, role, optional password),
// change a role, set a password, delete. Deleting a user ends their sessions and tokens.

import * as api from "./api.js";
import { clearFieldErrors, formatTime, h, nextId, problemList, routedView, showFieldErrors } from "./dom.js";
import * as session from "./session.js";

const ROLES = [
  ["viewer", "viewer (reads, runs nothing)"],
  ["editor", "editor (runs jobs, saves scenarios)"],
  ["admin", "admin (everything, accounts too)"],
];

const roleSelect = (attrs, selected) => h("select", attrs, ...ROLES.map(([value, label]) => h("option", { value, selected: value === selected }, label)));

export const render = routedView(async (container, _params, life) => {
  const who = session.current();
  if (!session.isAdmin()) {
    container.replaceChildren(
      h("section", { class: "card" }, h("h2", {}, "Users"), h("p", { class: "problems", id: "needs-admin" }, `This page needs the admin role; you are signed in as ${who?.user ?? "nobody"} (${who?.role ?? "no role"}).`)),
    );
    return;
  }
  const rows = h("tbody");
  const status = h("p", { class: "hint", role: "status" });
  const problems = h("div", { class: "problems", role: "alert" });

  async function load() {
    let page;
    try {
      page = await api.listUsers();
    } catch (e) {
      if (life.ended) return;
      problems.replaceChildren(problemList(`Could not list the users: ${e.message}`, e.errors));
      return;
    }
    if (life.ended) return;
    const items = page.items || [];
    rows.replaceChildren(...items.map(row));
    status.textContent = `${items.length} user${items.length === 1 ? "" : "s"}.`;
  }

  function row(user) {
    const note = h("span", { class: "field-error", role: "alert" });
    const done = h("span", { class: "hint", role: "status" });
    const say = (text, ok) => {
      note.textContent = ok ? "" : text;
      done.textContent = ok ? text : "";
    };
    const attempt = async (what, f) => {
      say("", true);
      try {
        await f();
      } catch (e) {
        const fields = (e.errors || []).map((x) => (x.field ? `${x.field} ${x.message}` : x.message));
        say(`Could not ${what}: ${fields.length ? fields.join("; ") : e.message}`, false);
        return false;
      }
      return true;
    };
    const self = user.name === who.user;
    const role = roleSelect({ class: "user-role", "aria-label": `role of ${user.name}` }, user.role);
    role.addEventListener("change", async () => {
      const to = role.value;
      if (self && to !== "admin" && !confirm(`Take the admin role from yourself (${user.name})? You will no longer see this page.`)) {
        role.value = user.role;
        return;
      }
      if (await attempt("change the role", () => api.updateUser(user.name, { role: to }))) {
        user.role = to;
        say(`Role now ${to}.`, true);
        if (self) location.reload(); // what this page offers follows the role
      } else role.value = user.role;
    });
    const password = h("input", { type: "password", class: "user-password", autocomplete: "new-password", placeholder: "new password", "aria-label": `new password for ${user.name}` });
    const setPassword = h(
      "button",
      {
        type: "button",
        class: "small",
        onclick: async () => {
          if (!password.value) {
            say("Type the new password first.", false);
            password.focus();
            return;
          }
          if (await attempt("set the password", () => api.updateUser(user.name, { password: password.value }))) {
            password.value = "";
            user.has_password = true;
            passwordCell.textContent = "yes";
            say("Password set.", true);
          }
        },
      },
      "Set password",
    );
    const remove = h(
      "button",
      {
        type: "button",
        class: "small danger",
        "aria-label": `Delete ${user.name}`,
        onclick: async () => {
          const warning = self ? " This is you: you will be signed out." : "";
          if (!confirm(`Delete the user ${user.name}? Their sessions and tokens go too; their jobs and scenarios stay.${warning}`)) return;
          if (!(await attempt("delete the user", () => api.deleteUser(user.name)))) return;
          if (self) location.reload(); // signed out: the login screen
          else await load();
        },
      },
      "Delete",
    );
    const passwordCell = h("td", {}, user.has_password ? "yes" : "no");
    return h(
      "tr",
      { dataset: { name: user.name } },
      h("th", { scope: "row" }, user.name, self ? h("span", { class: "hint" }, " (you)") : null),
      h("td", {}, role),
      passwordCell,
      h("td", {}, formatTime(user.created_at)),
      h("td", {}, h("span", { class: "actions" }, password, setPassword, remove), note, done),
    );
  }

  const ids = { name: nextId("u"), role: nextId("u"), password: nextId("u") };
  const name = h("input", { type: "text", id: ids.name, required: true, autocomplete: "off", spellcheck: "false" });
  const role = roleSelect({ id: ids.role }, "editor");
  const password = h("input", { type: "password", id: ids.password, autocomplete: "new-password", placeholder: "none (login link)" });
  const add = h("button", { type: "submit", class: "primary" }, "Add user");
  const field = (key, label, control) => h("div", { class: "field", dataset: { field: key } }, h("label", { for: ids[key] }, label), control, h("p", { class: "field-error", role: "alert" }));
  const form = h("form", { class: "source-grid user-form", novalidate: true, onsubmit: submit }, field("name", "Name", name), field("role", "Role", role), field("password", "Password (optional)", password), h("div", { class: "field" }, add));

  async function submit(event) {
    event.preventDefault();
    clearFieldErrors(form);
    problems.replaceChildren();
    const body = { name: name.value.trim(), role: role.value };
    if (!body.name) {
      showFieldErrors(form, [{ field: "name", message: "a user needs a name" }]);
      return;
    }
    if (password.value) body.password = password.value;
    add.disabled = true;
    try {
      await api.createUser(body);
      name.value = "";
      password.value = "";
      await load();
      status.textContent = `Added ${body.name}.`;
    } catch (e) {
      const unplaced = e instanceof api.ApiError ? showFieldErrors(form, e.errors) : [];
      if (unplaced.length || !e.errors?.length) problems.replaceChildren(problemList(`Could not add the user: ${e.message}`, unplaced));
    } finally {
      add.disabled = false;
    }
  }

  container.replaceChildren(
    h(
      "section",
      { class: "card users" },
      h("h2", {}, "Users"),
      h("p", { class: "hint" }, "Roles: viewer < editor < admin. A user without a password signs in with a one-time link: ", h("code", {}, "csdlab login-link --user NAME"), "."),
      form,
      problems,
      h(
        "div",
        { class: "table-scroll wide" },
        h("table", { class: "compact", id: "user-list" }, h("thead", {}, h("tr", {}, ...["Name", "Role", "Password", "Created", ""].map((c) => h("th", { scope: "col" }, c)))), rows),
      ),
      status,
    ),
  );
  await load();
});
