// Plain canvas line plots for the consoles (no library, nothing fetched).
"use strict";
const COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf"];

function plotLines(canvas, series, options) {
  // series: [{name, x: [...], y: [...], colour?, dots?}], options: {xmin, xmax, xlabel}
  const ratio = window.devicePixelRatio || 1;
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * ratio)) { canvas.width = Math.round(w * ratio); }
  if (canvas.height !== Math.round(h * ratio)) { canvas.height = Math.round(h * ratio); }
  const g = canvas.getContext("2d");
  g.setTransform(ratio, 0, 0, ratio, 0, 0);
  g.clearRect(0, 0, w, h);
  const left = 56, right = 8, top = 8, bottom = 22;
  let xmin = options.xmin, xmax = options.xmax, ymin = Infinity, ymax = -Infinity;
  for (const s of series) {
    for (let i = 0; i < s.x.length; i++) {
      const v = s.y[i];
      if (v === null || !isFinite(v)) continue;
      if (xmin === undefined || s.x[i] >= xmin) { ymin = Math.min(ymin, v); ymax = Math.max(ymax, v); }
    }
    if (options.xmin === undefined && s.x.length) {
      xmin = Math.min(xmin === undefined ? Infinity : xmin, s.x[0]);
      xmax = Math.max(xmax === undefined ? -Infinity : xmax, s.x[s.x.length - 1]);
    }
  }
  if (!isFinite(ymin)) { ymin = -1; ymax = 1; }
  if (ymin === ymax) { ymin -= 1; ymax += 1; }
  if (xmin === undefined || xmin === xmax) { xmin = (xmin || 0) - 1; xmax = (xmax || 0) + 1; }
  const pad = 0.05 * (ymax - ymin); ymin -= pad; ymax += pad;
  const X = (x) => left + (x - xmin) / (xmax - xmin) * (w - left - right);
  const Y = (y) => top + (ymax - y) / (ymax - ymin) * (h - top - bottom);
  g.strokeStyle = "#ccd"; g.fillStyle = "#556"; g.font = "11px sans-serif"; g.lineWidth = 1;
  for (let k = 0; k <= 4; k++) {
    const y = ymin + k * (ymax - ymin) / 4;
    g.beginPath(); g.moveTo(left, Y(y)); g.lineTo(w - right, Y(y)); g.stroke();
    g.fillText(y.toPrecision(3), 2, Y(y) + 4);
  }
  for (let k = 0; k <= 4; k++) {
    const x = xmin + k * (xmax - xmin) / 4;
    g.fillText(x.toPrecision(3), X(x) - 10, h - 6);
  }
  series.forEach((s, n) => {
    g.strokeStyle = g.fillStyle = s.colour || COLOURS[n % COLOURS.length];
    g.lineWidth = 1.5;
    g.beginPath();
    let pen = false;
    for (let i = 0; i < s.x.length; i++) {
      const v = s.y[i];
      if (v === null || !isFinite(v) || s.x[i] < xmin) { pen = false; continue; }
      if (s.dots) { g.fillRect(X(s.x[i]) - 2, Y(v) - 2, 4, 4); }
      if (pen) { g.lineTo(X(s.x[i]), Y(v)); } else { g.moveTo(X(s.x[i]), Y(v)); pen = true; }
    }
    g.stroke();
  });
}

function legend(element, names) {
  element.replaceChildren(...names.map((name, n) => {
    const span = document.createElement("span");
    span.style.color = COLOURS[n % COLOURS.length];
    span.textContent = "\u25a0 " + name;
    return span;
  }));
}

function cell(row, text, cls) {
  const td = document.createElement("td");
  td.textContent = text === null || text === undefined ? "" : String(text);
  if (cls) td.className = cls;
  row.appendChild(td);
  return td;
}

function fillTable(table, header, rows) {
  const head = document.createElement("tr");
  for (const h of header) { const th = document.createElement("th"); th.textContent = h; head.appendChild(th); }
  const out = [head];
  for (const r of rows) { const tr = document.createElement("tr"); r.forEach((v) => cell(tr, v)); out.push(tr); }
  if (!rows.length) {  // a header over nothing reads as a table still loading: say there is none
    const tr = document.createElement("tr"), td = document.createElement("td");
    td.colSpan = header.length; td.className = "none"; td.textContent = "none so far";
    tr.appendChild(td); out.push(tr);
  }
  table.replaceChildren(...out);
}

function fmt(value, digits) {
  if (value === null || value === undefined) return "\u2013";
  if (typeof value === "number") return value.toFixed(digits === undefined ? 3 : digits);
  return String(value);
}
