// An editable table of numeric pairs: profile breakpoints [[t_s, value], ...] and
// PID-disconnect windows [[t0, t1], ...]. Each row carries the API's dotted path
// (`engine.n2_rpm[2]`) in data-field so validation errors land on the row they name.

import { h, nextId } from "./dom.js";

/**
 * `spec` = {field, caption, columns: [label0, label1], rows: [[a, b], ...], onChange(rows),
 * newRow(rows) -> [a, b]}
 */
export function breakpointTable(spec) {
  let rows = spec.rows.map((r) => [...r]);
  const body = h("tbody");
  const errorId = nextId("err");
  const root = h(
    "div",
    { class: "breakpoints", dataset: { field: spec.field } },
    h(
      "div",
      { class: "table-scroll" },
      h(
        "table",
        {},
        h("caption", { class: "visually-hidden" }, spec.caption),
        h(
          "thead",
          {},
          h("tr", {}, h("th", { scope: "col" }, "#"), ...spec.columns.map((c) => h("th", { scope: "col" }, c)), h("th", { scope: "col" }, h("span", { class: "visually-hidden" }, "Actions"))),
        ),
        body,
      ),
    ),
    h("p", { class: "field-error", id: errorId, role: "alert" }),
    h("button", { type: "button", class: "small", onclick: addRow }, `Add ${spec.rowName || "row"}`),
  );

  function changed() {
    spec.onChange(rows.map((r) => [...r]));
  }

  function addRow() {
    rows.push(spec.newRow(rows));
    render();
    changed();
    body.querySelector("tr:last-child input")?.focus();
  }

  function render() {
    body.replaceChildren(
      ...rows.map((row, i) =>
        h(
          "tr",
          { dataset: { field: `${spec.field}[${i}]` } },
          h("th", { scope: "row" }, String(i + 1)),
          ...row.map((value, j) =>
            h(
              "td",
              {},
              h("input", {
                type: "number",
                step: "any",
                inputmode: "decimal",
                value: String(value),
                "aria-label": `${spec.columns[j]}, row ${i + 1}`,
                oninput: (e) => {
                  const v = e.target.valueAsNumber;
                  e.target.classList.toggle("invalid", !Number.isFinite(v));
                  if (Number.isFinite(v)) {
                    rows[i][j] = v;
                    changed();
                  }
                },
              }),
            ),
          ),
          h(
            "td",
            {},
            h(
              "button",
              {
                type: "button",
                class: "icon",
                "aria-label": `Remove row ${i + 1}`,
                title: "Remove row",
                disabled: spec.minRows !== undefined && rows.length <= spec.minRows,
                onclick: () => {
                  rows.splice(i, 1);
                  render();
                  changed();
                },
              },
              "×",
            ),
          ),
        ),
      ),
    );
  }

  render();
  return {
    element: root,
    /** True when every cell holds a number. */
    valid: () => ![...body.querySelectorAll("input")].some((i) => !Number.isFinite(i.valueAsNumber)),
  };
}
