// The plant page: one card per machine, from the fleet the server streams (SSE "fleet").
// Text goes in through textContent only; the page's CSP allows no inline script or style.

import { connect } from "/static/live.js";
import { el } from "/static/chart.js";

const LINK_TEXT = { live: "live", reconnecting: "reconnecting…", connecting: "connecting…" };

function percent(rate) {
  return rate === null ? "–" : `${(100 * rate).toFixed(1)}%`;
}

function number(value, digits) {
  return value === null || value === undefined ? "–" : Number(value).toFixed(digits);
}

// A sparkline of the last readings over the tolerance band; out-of-tolerance points in red.
function sparkline(recent, desired, tolerance) {
  const svg = el("svg", { class: "spark", viewBox: "0 0 120 24", role: "img",
    "aria-label": "last parts" });
  if (!recent.length || desired === null || tolerance === null) return svg;
  const values = recent.map((r) => r[1]);
  const lo = Math.min(desired - 1.5 * tolerance, ...values);
  const hi = Math.max(desired + 1.5 * tolerance, ...values);
  const y = (v) => 22 - ((v - lo) / (hi - lo || 1)) * 20;
  const x = (i) => 2 + (recent.length === 1 ? 58 : (i * 116) / (recent.length - 1));
  el("rect", { class: "band", x: 0, width: 120, y: y(desired + tolerance),
    height: y(desired - tolerance) - y(desired + tolerance) }, svg);
  el("polyline", { class: "trace",
    points: recent.map((r, i) => `${x(i).toFixed(1)},${y(r[1]).toFixed(1)}`).join(" ") }, svg);
  recent.forEach((r, i) => {
    if (!r[2]) el("circle", { class: "out", cx: x(i).toFixed(1), cy: y(r[1]).toFixed(1), r: 1.8 }, svg);
  });
  return svg;
}

function card(machine) {
  const node = document.getElementById("machine-template").content.firstElementChild.cloneNode(true);
  node.dataset.machine = machine.machine;
  node.classList.add(machine.state);
  const name = node.querySelector(".machine-name");
  if (machine.page) {
    const a = document.createElement("a");
    a.href = machine.page;
    a.textContent = machine.machine;
    name.appendChild(a);
  } else {
    name.textContent = machine.machine;
  }
  const state = node.querySelector(".state");
  state.textContent = machine.state;
  state.classList.add(`state-${machine.state}`);
  node.querySelector(".law").textContent = machine.law ? `law ${machine.law}` : "";
  const body = node.querySelector("tbody");
  for (const f of machine.features) {
    const row = document.createElement("tr");
    row.dataset.feature = f.name;
    row.title = f.law ? `law ${f.law}` : "";
    const cells = [f.name, f.last_part ?? "–", percent(f.rate),
      f.offset === null ? "–" : `${number(f.offset, 4)} ${machine.unit || ""}`];
    cells.forEach((text, i) => {
      const td = document.createElement("td");
      td.textContent = String(text);
      td.className = ["name", "part num", "rate num", "offset num"][i];
      row.appendChild(td);
    });
    const spark = document.createElement("td");
    spark.className = "spark-cell";
    spark.appendChild(sparkline(f.recent, f.desired, f.tolerance));  // the feature's own band
    row.appendChild(spark);
    body.appendChild(row);
  }
  const list = node.querySelector(".machine-alarms");
  for (const a of machine.alarms) {
    const li = document.createElement("li");
    li.textContent = `${a.kind}${a.holding ? " (holding)" : ""}: ${a.message}`;
    list.appendChild(li);
  }
  return node;
}

function render(fleet) {
  const broker = document.getElementById("broker");
  broker.textContent = fleet.broker_up ? "broker connected" : "broker unreachable";
  broker.className = `link ${fleet.broker_up ? "live" : "reconnecting"}`;
  const counts = document.getElementById("counts");
  counts.replaceChildren(...Object.entries(fleet.counts).map(([state, n]) => {
    const span = document.createElement("span");
    span.className = `count-${state}`;
    span.textContent = `${n} ${state}`;
    return span;
  }));
  document.getElementById("empty").hidden = fleet.machines.length > 0;
  document.getElementById("machines").replaceChildren(...fleet.machines.map(card));
}

connect("/api/events", { fleet: render }, (state) => {
  const link = document.getElementById("link");
  link.textContent = LINK_TEXT[state] || state;
  link.className = `link ${state}`;
});
