// The study dashboard: polls the study's sessions, drills down to a session and a trial.
// Every text from a manifest goes in with textContent, never as markup.
"use strict";
const ui = (id) => document.getElementById(id);
const study = window.motorlabStudy = { sessions: [], polls: 0, chosen: null, trace: null, last: null, shown: null };

function link(row, label, onclick) {
  const td = document.createElement("td");
  const a = document.createElement("a");
  a.textContent = label;
  a.addEventListener("click", onclick);
  td.appendChild(a);
  row.appendChild(td);
}

async function poll() {
  try {
    const response = await fetch("/api/sessions");
    const data = await response.json();
    study.polls += 1;
    ui("updated").textContent = "read " + new Date().toLocaleTimeString();
    const text = JSON.stringify(data);
    if (text === study.last) { if (study.chosen) await showSession(); return; }  // nothing new
    study.last = text;
    study.sessions = data.sessions;
    ui("study").textContent = data.study;
    ui("count").textContent = String(data.sessions.length);
    ui("recorded").textContent = String(data.sessions.reduce((n, s) => n + s.recorded, 0));
    const head = document.createElement("tr");
    for (const h of ["participant", "session", "status", "trials", "problems", "last activity", ""]) {
      const th = document.createElement("th"); th.textContent = h; head.appendChild(th);
    }
    const rows = data.sessions.map((s) => {
      const tr = document.createElement("tr");
      tr.dataset.key = s.key;
      cell(tr, s.participant); cell(tr, s.session); cell(tr, s.status);
      cell(tr, s.recorded + " / " + (s.expected === null ? "?" : s.expected));
      cell(tr, s.problems.join("; "), s.problems.length ? "problem" : "");
      cell(tr, s.last_activity_utc || "");
      link(tr, "trials", () => { study.chosen = s.key; showSession(); });
      return tr;
    });
    ui("sessions").replaceChildren(head, ...rows);
    if (study.chosen) await showSession();
  } catch (error) {
    ui("updated").textContent = "cannot reach the dashboard";
  }
}

async function showSession() {
  const key = study.chosen;
  const response = await fetch("/api/session/" + encodeURIComponent(key));
  if (!response.ok) { ui("chosen").textContent = "(gone)"; return; }
  const data = await response.json();
  const text = key + JSON.stringify(data);
  if (text === study.shown) return;  // nothing new: the rows stay as they are
  study.shown = text;
  ui("chosen").textContent = key;
  const names = [];
  for (const t of data.trials) for (const k of Object.keys(t.result || {})) if (!names.includes(k)) names.push(k);
  const head = document.createElement("tr");
  for (const h of ["run", "kind", "systems", "ticks", ...names, "problem", ""]) {
    const th = document.createElement("th"); th.textContent = h; head.appendChild(th);
  }
  const rows = data.trials.map((t) => {
    const tr = document.createElement("tr");
    cell(tr, t.run); cell(tr, t.kind);
    cell(tr, Array.isArray(t.systems) ? t.systems.join("/") : t.systems); cell(tr, t.ticks);
    for (const n of names) cell(tr, fmt((t.result || {})[n], 4));
    cell(tr, t.problem || "", t.problem ? "problem" : "");
    link(tr, "traces", () => showTrace(key, t.file));
    return tr;
  });
  ui("trials").replaceChildren(head, ...rows);
}

async function showTrace(key, file) {
  const response = await fetch("/api/session/" + encodeURIComponent(key) + "/" + encodeURIComponent(file));
  if (!response.ok) { ui("trial-name").textContent = "(not readable)"; return; }
  const data = await response.json();
  study.trace = data;
  ui("trial-name").textContent = data.file + " (" + data.ticks + " ticks)";
  const names = Object.keys(data.fields);
  plotLines(ui("trace"), names.map((n) => ({ name: n, x: data.t_s, y: data.fields[n] })), {});
  legend(ui("trace-legend"), names);
}

window.addEventListener("DOMContentLoaded", () => { poll(); setInterval(poll, 1000); });
