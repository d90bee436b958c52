// `#/tokens`: the signed-in user's API tokens (ACCESS.md): list them, create one (its secret
// is shown here once, with a copy button) and revoke them. Scripts send a token as
// `Authorization: Bearer …`.

import * as api from "./api.js";
import { clearFieldErrors, copyText, formatTime, h, problemList, routedView, showFieldErrors } from "./dom.js";
import * as session from "./session.js";

export const render = routedView(async (container, _params, life) => {
  const who = session.current();
  const rows = h("tbody");
  const status = h("p", { class: "hint", role: "status" });
  const problems = h("div", { class: "problems", role: "alert" });
  const secretSlot = h("div", { "aria-live": "polite" });

  async function load() {
    let page;
    try {
      page = await api.listTokens();
    } catch (e) {
      if (life.ended) return;
      problems.replaceChildren(problemList(`Could not list the tokens: ${e.message}`, e.errors));
      return;
    }
    if (life.ended) return;
    const items = page.items || [];
    rows.replaceChildren(...items.map(row));
    status.textContent = items.length ? `${items.length} token${items.length > 1 ? "s" : ""}.` : "No tokens yet.";
  }

  function row(token) {
    const note = h("span", { class: "field-error", role: "alert" });
    const revoke = h(
      "button",
      {
        type: "button",
        class: "small danger",
        "aria-label": `Revoke ${token.name}`,
        onclick: async () => {
          if (!confirm(`Revoke the token “${token.name}”? Scripts using it stop working at once.`)) return;
          note.textContent = "";
          revoke.disabled = true;
          try {
            await api.revokeToken(token.id);
            await load();
          } catch (e) {
            revoke.disabled = false;
            note.textContent = `Could not revoke it: ${e.message}`;
          }
        },
      },
      "Revoke",
    );
    return h(
      "tr",
      { dataset: { id: token.id } },
      h("th", { scope: "row" }, token.name),
      h("td", {}, formatTime(token.created_at)),
      h("td", {}, token.expires_at ? formatTime(token.expires_at) : "never"),
      h("td", {}, token.last_used_at ? formatTime(token.last_used_at) : "never"),
      h("td", {}, revoke, " ", note),
    );
  }

  const name = h("input", { type: "text", id: "token-name", required: true, autocomplete: "off", placeholder: "e.g. ci" });
  const days = h("input", { type: "number", id: "token-days", min: "1", step: "1", placeholder: "never expires" });
  const create = h("button", { type: "submit", class: "primary" }, "Create token");
  const form = h(
    "form",
    { class: "source-grid token-form", novalidate: true, onsubmit: submit },
    h("div", { class: "field", dataset: { field: "name" } }, h("label", { for: "token-name" }, "Name"), name, h("p", { class: "field-error", role: "alert" })),
    h("div", { class: "field", dataset: { field: "expires_in_days" } }, h("label", { for: "token-days" }, "Expires after (days, optional)"), days, h("p", { class: "field-error", role: "alert" })),
    h("div", { class: "field" }, create),
  );

  async function submit(event) {
    event.preventDefault();
    clearFieldErrors(form);
    problems.replaceChildren();
    const body = { name: name.value.trim() };
    if (!body.name) {
      showFieldErrors(form, [{ field: "name", message: "give the token a name, e.g. what uses it" }]);
      return;
    }
    if (days.value.trim()) {
      const n = Number(days.value);
      if (!Number.isInteger(n) || n < 1) {
        showFieldErrors(form, [{ field: "expires_in_days", message: "a whole number of days, 1 or more" }]);
        return;
      }
      body.expires_in_days = n;
    }
    create.disabled = true;
    try {
      const made = await api.createToken(body);
      showSecret(made);
      name.value = "";
      days.value = "";
      await load();
    } catch (e) {
      const unplaced = e instanceof api.ApiError ? showFieldErrors(form, e.errors) : [];
      if (unplaced.length || !e.errors?.length) problems.replaceChildren(problemList(`Could not create the token: ${e.message}`, unplaced));
    } finally {
      create.disabled = false;
    }
  }

  /** The new token's secret: shown once, never again. */
  function showSecret(made) {
    const secret = h("input", { type: "text", id: "token-secret", readonly: true, value: made.token, class: "secret", "aria-label": `the secret of token ${made.name}` });
    const copied = h("span", { class: "hint", role: "status" });
    secretSlot.replaceChildren(
      h(
        "div",
        { class: "card secret-box", id: "new-token" },
        h("h3", {}, `Token “${made.name}” created`),
        h("p", { class: "warn" }, h("strong", {}, "Copy it now: it will not be shown again. "), "Keep it like a password; revoke it if it leaks."),
        h(
          "div",
          { class: "actions" },
          secret,
          h("button", { type: "button", id: "copy-token", onclick: async () => (copied.textContent = (await copyText(made.token)) ? "Copied." : "Copy failed: select it and copy by hand.") }, "Copy"),
          h("button", { type: "button", onclick: () => secretSlot.replaceChildren() }, "Done"),
          copied,
        ),
        h("p", { class: "hint" }, "Use it as ", h("code", {}, "Authorization: Bearer …"), made.expires_at ? `; it expires ${formatTime(made.expires_at)}.` : "; it does not expire."),
      ),
    );
    secret.select();
  }
  life.add(() => secretSlot.replaceChildren());

  container.replaceChildren(
    h(
      "section",
      { class: "card tokens" },
      h("h2", {}, "API tokens"),
      h("p", { class: "hint" }, `Tokens let scripts and the command line act as ${who?.user ?? "you"} (${who?.role ?? "?"}).`),
      secretSlot,
      form,
      problems,
      h(
        "div",
        { class: "table-scroll wide" },
        h("table", { class: "compact", id: "token-list" }, h("thead", {}, h("tr", {}, ...["Name", "Created", "Expires", "Last used", ""].map((c) => h("th", { scope: "col" }, c)))), rows),
      ),
      status,
    ),
  );
  await load();
});
