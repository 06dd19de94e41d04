// flowdir calculator page. The server (POST /api/v1/motion → flowdir.motion) does
// all the arithmetic and every angle; this script reads the form, checks that the
// inputs are numbers, and formats and draws what the server answers.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);
  const API = "/api/v1/motion";
  const DEBOUNCE_MS = 180;

  // API field → input id (for putting a message next to the right input).
  const INPUT_OF = {
    dx: "dx", dy: "dy", dt: "dt", fps: "fps", sigma_px: "sigma",
    reference: "reference", y_axis: "y-axis", range: "range",
  };
  const DEFAULTS = {
    dx: "", dy: "", dt: "", fps: "", sigma: "",
    reference: "right-ccw", "y-axis": "down", range: "signed",
  };
  const EXAMPLES = {
    "example-car": { dx: "15", dy: "-8", dt: "0.04", reference: "right-ccw", "y-axis": "down" },
    "example-drone": { dx: "-10", dy: "15", fps: "30", reference: "down-cw", "y-axis": "down" },
  };
  const TEXT_INPUTS = ["dx", "dy", "dt", "fps", "sigma"];
  const START_TEXT = "Enter Δx, Δy and Δt — or try an example.";
  // Below this width the results sit under the form (style.css: .layout).
  const STACKED = "(max-width: 940px)";
  const HINTS = {};
  const NUMBER = /^[+-]?(\d+(\.\d*)?|\.\d+)(e[+-]?\d+)?$/i;
  // What a number looks like while it is being typed ("-", "1.", "2e"): no error yet.
  const TYPING = /^[+-]?\d*\.?\d*(e[+-]?)?$/i;

  let references = null; // from /api/v1/info: where each reference's 0° and +90° are on screen
  let last = null; // the last answer shown
  let seq = 0;
  let inflight = null;
  let timer = null;
  const touched = new Set();
  const left = new Set(); // fields the user has typed in and then left
  let typing = new Set(); // fields whose text is an unfinished number

  // --- formatting -------------------------------------------------------------

  const minus = (s) => s.replace(/^-/, "−").replace(/e-/, "e−");
  function num(v, digits = 6) {
    if (v === null || v === undefined || !Number.isFinite(v)) return "—";
    return minus(String(Number(v.toPrecision(digits))));
  }
  const ascii = (s) => s.replace(/−/g, "-");
  function deg(v, decimals = 2) {
    if (v === null || v === undefined) return "—";
    const s = v.toFixed(decimals);
    return minus(Number(s) === 0 ? (0).toFixed(decimals) : s) + "°";
  }
  const paren = (v) => (v < 0 ? `(${num(v)})` : num(v));

  function el(tag, attrs = {}, text) {
    const node = document.createElementNS("http://www.w3.org/2000/svg", tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    if (text !== undefined) node.textContent = text;
    return node;
  }
  function html(tag, cls, text) {
    const node = document.createElement(tag);
    if (cls) node.className = cls;
    if (text !== undefined) node.textContent = text;
    return node;
  }

  // --- reading and checking the form ------------------------------------------------

  function parse(id) {
    const raw = $(id).value.trim();
    // Accept the typographic minus and a lone decimal comma people paste in.
    const t = raw.replace(/[\u2212\u2013]/g, "-").replace(/^([+-]?\d*),(\d+)$/, "$1.$2");
    if (t === "") return { empty: true, raw };
    if (!NUMBER.test(t)) return { bad: true, raw, typing: TYPING.test(t) };
    const value = Number(t);
    if (!Number.isFinite(value)) return { bad: true, raw };
    return { value, raw };
  }

  const notNumber = (p, what) => `“${p.raw}” is not a number — enter ${what}`;

  function readForm() {
    const errors = {};
    typing = new Set();
    const mark = (id, p) => p.typing && typing.add(id);
    const body = {
      reference: $("reference").value,
      y_axis: $("y-axis").value,
      range: $("range").value,
    };
    for (const [id, what] of [["dx", "Δx in pixels"], ["dy", "Δy in pixels"]]) {
      const p = parse(id);
      if (p.empty) errors[id] = `Enter ${what}`;
      else if (p.bad) errors[id] = notNumber(p, what);
      else body[id] = p.value;
      mark(id, p);
    }
    const dt = parse("dt");
    const fps = parse("fps");
    mark("dt", dt);
    mark("fps", fps);
    if (dt.empty && fps.empty) {
      errors.dt = "Enter Δt in seconds, or the frame rate";
    } else if (!dt.empty && !fps.empty) {
      errors.fps = "Give Δt or the frame rate, not both";
    } else if (!dt.empty) {
      if (dt.bad) errors.dt = notNumber(dt, "Δt in seconds");
      else if (dt.value === 0) errors.dt = "Δt must be greater than 0 s: the two positions need time between them";
      else if (dt.value < 0) errors.dt = "Δt cannot be negative: it is the time from the first position to the second";
      else body.dt = dt.value;
    } else {
      if (fps.bad) errors.fps = notNumber(fps, "the frame rate");
      else if (fps.value === 0) errors.fps = "The frame rate must be greater than 0 fps";
      else if (fps.value < 0) errors.fps = "The frame rate cannot be negative";
      else body.fps = fps.value;
    }
    const sigma = parse("sigma");
    mark("sigma", sigma);
    if (sigma.bad) errors.sigma = notNumber(sigma, "σ in pixels, or leave it empty");
    else if (!sigma.empty && sigma.value < 0) errors.sigma = "σ cannot be negative";
    else if (!sigma.empty) body.sigma_px = sigma.value;
    return { body, errors };
  }

  // Returns the ids whose message is now shown, in the order of the form.
  function showErrors(errors, all) {
    const shownIds = [];
    for (const id of [...TEXT_INPUTS, "reference", "y-axis", "range"]) {
      const box = $(`${id}-error`);
      // Untouched empty fields stay quiet while typing; Calculate shows everything.
      const shown = all || touched.has(id) || (id === "dt" && touched.has("fps"));
      const visible = id in errors && shown && (all || !typing.has(id) || left.has(id));
      box.textContent = visible ? errors[id] : "";
      box.hidden = !visible;
      $(id).setAttribute("aria-invalid", visible ? "true" : "false");
      if (visible) shownIds.push(id);
    }
    formError("");
    return shownIds;
  }

  // What the results panel says while there is no result: the problem the form shows
  // (the same words as next to the field), else what is still missing.
  function pendingText(errors, shownIds) {
    if (shownIds.length) {
      const more = shownIds.length - 1;
      return errors[shownIds[0]] + (more ? ` (and ${more} more ${more === 1 ? "problem" : "problems"} above)` : "");
    }
    const empty = (id) => $(id).value.trim() === "";
    const missing = [];
    if (empty("dx")) missing.push("Δx");
    if (empty("dy")) missing.push("Δy");
    if (empty("dt") && empty("fps")) missing.push("Δt (or the frame rate)");
    if (missing.length === 3) return START_TEXT;
    if (missing.length) return `Enter ${missing.join(" and ")} to see the result.`;
    return "Finish the number you are typing to see the result.";
  }

  function showError(id, message) {
    const box = $(`${id}-error`);
    box.textContent = message;
    box.hidden = false;
    $(id).setAttribute("aria-invalid", "true");
  }

  function formError(text) {
    $("form-error").textContent = text;
    $("form-error").hidden = !text;
  }

  // --- talking to the server ------------------------------------------------------

  // all: show every problem (Calculate, an example); reveal: bring the results into view
  // when they sit below the form (a narrow screen).
  async function update(all = false, reveal = false) {
    clearTimeout(timer);
    const { body, errors } = readForm();
    const shownIds = showErrors(errors, all);
    if (Object.keys(errors).length) {
      seq += 1; // drop any answer still on its way
      clearResults(pendingText(errors, shownIds), shownIds.length > 0);
      return;
    }
    const mine = ++seq;
    if (inflight) inflight.abort();
    inflight = new AbortController();
    let answer;
    let ok;
    try {
      const r = await fetch(API, {
        method: "POST",
        headers: { "Content-Type": "application/json", Accept: "application/json" },
        body: JSON.stringify(body),
        signal: inflight.signal,
      });
      ok = r.ok;
      answer = await r.json().catch(() => ({ message: `The server answered ${r.status} ${r.statusText}.` }));
    } catch (err) {
      if (err.name === "AbortError" || mine !== seq) return;
      clearResults("No result: the server could not be reached.", true);
      formError(`Could not reach the flowdir server (${err.message}). Is “flowdir serve” running?`);
      return;
    }
    if (mine !== seq) return;
    if (!ok) {
      clearResults(answer.message || "The server could not compute this.", true);
      const id = INPUT_OF[answer.field];
      if (id) {
        showError(id, answer.message);
      } else {
        formError(answer.message || "The server could not compute this.");
      }
      return;
    }
    render(answer, body);
    if (reveal) revealResults();
  }

  function revealResults() {
    if (!window.matchMedia(STACKED).matches) return;
    const box = $("results").getBoundingClientRect();
    if (box.top >= 0 && box.top <= window.innerHeight * 0.25) return; // already in view
    const smooth = !window.matchMedia("(prefers-reduced-motion: reduce)").matches;
    $("results").scrollIntoView({ block: "start", behavior: smooth ? "smooth" : "auto" });
  }

  function later() {
    clearTimeout(timer);
    timer = setTimeout(() => update(false), DEBOUNCE_MS);
  }

  // --- showing results ---------------------------------------------------------------

  function clearResults(message = START_TEXT, problem = false) {
    last = null;
    const d = $("direction");
    d.textContent = "—";
    d.classList.remove("undefined");
    $("direction-words").textContent = message;
    $("direction-words").classList.toggle("problem", problem);
    $("direction-ref").textContent = "";
    for (const id of ["vx", "vy", "speed"]) $(id).textContent = "—";
    $("formulas").replaceChildren(html("li", "muted", "The formulas appear here with your numbers."));
    $("formula-note").textContent = "";
    $("dt-hint").textContent = HINTS.dt;
    clearChart();
    drawDial(null);
  }

  function valueWithUnit(id, value, sigma, unit) {
    const node = $(id);
    node.replaceChildren(document.createTextNode(num(value)));
    if (sigma !== undefined && sigma !== null) node.append(html("span", "pm", ` ± ${num(sigma, 3)}`));
    node.append(html("span", "unit-s", ` ${unit}`));
  }

  function referenceName(value) {
    const option = $("reference").querySelector(`option[value="${value}"]`);
    return option ? option.textContent : value;
  }

  function render(d, body) {
    last = { answer: d, body };
    $("direction-words").classList.remove("problem");
    const dir = $("direction");
    if (d.direction_deg === null) {
      dir.textContent = "undefined — no motion";
      dir.classList.add("undefined");
    } else {
      dir.classList.remove("undefined");
      dir.textContent = deg(d.direction_deg);
      if (d.direction_sigma_deg !== undefined && d.direction_sigma_deg !== null) {
        dir.append(html("span", "pm", ` ± ${deg(d.direction_sigma_deg, 2)}`));
      }
    }
    const words = $("direction-words");
    words.replaceChildren(document.createTextNode(d.moving ? d.description : "Δx and Δy are zero: nothing moved, so there is no direction."));
    if (d.moving) words.append(html("span", "compass", d.compass16));
    if (d.direction_determined === false && d.moving) {
      words.append(html("div", "warn", "Not determined: the displacement is within 3σ of zero, so the direction is mostly noise."));
    }
    const yText = d.y_axis === "down" ? "y-axis down (image coordinates)" : "y-axis up (math coordinates)";
    $("direction-ref").textContent = `${referenceName(d.reference)}: ${d.reference_label} · ${yText}`;
    valueWithUnit("vx", d.vx, d.vx_sigma, d.speed_unit);
    valueWithUnit("vy", d.vy, d.vy_sigma, d.speed_unit);
    valueWithUnit("speed", d.speed, d.speed_sigma, d.speed_unit);
    $("dt-hint").textContent = d.fps !== null ? `From the frame rate: Δt = 1/${num(d.fps)} s = ${num(d.dt)} s` : HINTS.dt;
    renderFormulas(d, body);
    drawChart(d);
    drawDial(d);
  }

  function renderFormulas(d, body) {
    const u = d.speed_unit;
    const lines = [];
    if (d.fps !== null) lines.push(`Δt = 1 / fps = 1 / ${num(d.fps)} = ${num(d.dt)} s`);
    const t = `${num(d.dt)} s`;
    lines.push(`Vx = Δx / Δt = ${num(d.dx)} px / ${t} = ${num(d.vx)} ${u}`);
    lines.push(`Vy = Δy / Δt = ${num(d.dy)} px / ${t} = ${num(d.vy)} ${u}`);
    lines.push(`|v| = √(Vx² + Vy²) = √(${paren(d.vx)}² + ${paren(d.vy)}²) = ${num(d.speed)} ${u}`);
    const f = d.formula;
    if (d.moving) {
      const wrap = d.range === "unsigned" ? " (taken into 0° … 360°)" : "";
      lines.push(`θ = atan2(${f.q}, ${f.p}) = atan2(${num(f.q_px)}, ${num(f.p_px)}) = ${deg(d.direction_deg)}${wrap}`);
    } else {
      lines.push("θ is undefined: |Δ| = 0 px has no direction");
    }
    if (d.speed_sigma !== undefined) {
      const s = num(body.sigma_px);
      if (d.direction_sigma_deg !== null) {
        lines.push(`σθ = σ / |Δ| = ${s} px / ${num(d.length_px)} px (rad) = ${deg(d.direction_sigma_deg)}`);
      }
      lines.push(`σv = σ / Δt = ${s} px / ${t} = ${num(d.speed_sigma)} ${u}`);
    }
    $("formulas").replaceChildren(...lines.map((line) => html("li", "", line)));
    $("formula-note").textContent = `In atan2(q, p), p is the displacement along the reference's 0° and q along its +90° (${d.reference_label}).`;
  }

  function summary() {
    const { answer: d, body } = last;
    const time = d.fps !== null ? `${num(d.fps)} fps (Δt = ${num(d.dt)} s)` : `Δt = ${num(d.dt)} s`;
    const y = d.y_axis === "down" ? "y-axis down, image coordinates" : "y-axis up, math coordinates";
    const pm = (s, digits = 3) => (s === undefined || s === null ? "" : ` ± ${num(s, digits)}`);
    const dirText = d.direction_deg === null
      ? "undefined — no motion"
      : `${deg(d.direction_deg)}${d.direction_sigma_deg ? ` ± ${deg(d.direction_sigma_deg)}` : ""} — ${d.description} (${d.compass16})`;
    const lines = [
      "flowdir — optical flow direction",
      `Input: Δx = ${num(d.dx)} px, Δy = ${num(d.dy)} px, ${time}; ${y}` +
        (body.sigma_px !== undefined ? `; σ = ${num(body.sigma_px)} px` : ""),
      `Direction: ${dirText}`,
      `Reference: ${referenceName(d.reference)} — ${d.reference_label}`,
      `Vx: ${num(d.vx)}${pm(d.vx_sigma)} ${d.speed_unit}`,
      `Vy: ${num(d.vy)}${pm(d.vy_sigma)} ${d.speed_unit}`,
      `Speed: ${num(d.speed)}${pm(d.speed_sigma)} ${d.speed_unit}`,
    ];
    return ascii(lines.join("\n")) + "\n";
  }

  async function copyResults() {
    const status = $("copy-status");
    if (!last) {
      status.textContent = "Nothing to copy yet — calculate first.";
      return;
    }
    const text = summary();
    try {
      await navigator.clipboard.writeText(text);
    } catch {
      // Older browsers or a denied permission: the selection route still works.
      const area = html("textarea");
      area.value = text;
      document.body.append(area);
      area.select();
      const done = document.execCommand("copy");
      area.remove();
      if (!done) {
        status.textContent = "Could not reach the clipboard; select the results and copy them by hand.";
        return;
      }
    }
    status.textContent = "Results copied to the clipboard.";
  }

  // --- chart -------------------------------------------------------------------------

  function clearChart() {
    const chart = $("chart");
    if (window.Plotly) window.Plotly.purge(chart);
    chart.replaceChildren(html("p", "muted chart-empty", "The velocity chart appears after a calculation."));
  }

  function drawChart(d) {
    const chart = $("chart");
    if (!window.Plotly) {
      chart.replaceChildren(html("p", "muted", "Chart unavailable (plotly.min.js did not load)."));
      return;
    }
    chart.querySelector(".chart-empty")?.remove();
    const values = [d.vx, d.vy, d.speed];
    const sigmas = [d.vx_sigma, d.vy_sigma, d.speed_sigma];
    const trace = {
      type: "bar",
      x: ["Vx", "Vy", "|v| speed"],
      y: values,
      marker: { color: ["#1d4ed8", "#0f766e", "#16191f"] },
      text: values.map((v) => num(v, 4)),
      textposition: "auto",
      hovertemplate: `%{x}: %{y:.6g} ${d.speed_unit}<extra></extra>`,
      cliponaxis: false,
    };
    if (d.speed_sigma !== undefined) {
      trace.error_y = { type: "data", array: sigmas, visible: true, color: "#5b6472", thickness: 1.5 };
    }
    const layout = {
      height: 260,
      margin: { l: 58, r: 10, t: 12, b: 32 },
      font: { family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size: 12, color: "#16191f" },
      paper_bgcolor: "rgba(0,0,0,0)",
      plot_bgcolor: "rgba(0,0,0,0)",
      yaxis: { title: { text: d.speed_unit }, zeroline: true, zerolinecolor: "#9aa3b2", zerolinewidth: 1.5, gridcolor: "#eef0f3", fixedrange: true },
      xaxis: { fixedrange: true },
      showlegend: false,
      bargap: 0.35,
    };
    window.Plotly.react(chart, [trace], layout, { displayModeBar: false, responsive: true });
  }

  // --- dial --------------------------------------------------------------------------

  const R = 100;
  const at = (u, r) => `${(u[0] * r).toFixed(2)},${(u[1] * r).toFixed(2)}`;
  // SVG arcs sweep clockwise on screen with flag 1.
  const sweep = (clockwise) => (clockwise ? 1 : 0);

  function arrowMarker(id, cls) {
    const m = el("marker", { id, viewBox: "0 0 10 10", refX: "7", refY: "5", markerWidth: "4", markerHeight: "4", orient: "auto-start-reverse", markerUnits: "strokeWidth" });
    m.append(el("path", { d: "M0,0 L10,5 L0,10 z", class: cls }));
    return m;
  }

  function drawDial(d) {
    const svg = $("dial");
    for (const node of [...svg.children]) if (node.tagName !== "title" && node.tagName !== "desc") node.remove();
    const refName = d ? d.reference : $("reference").value;
    const yAxis = d ? d.y_axis : $("y-axis").value;
    const ref = d ? d.screen : references && references[refName];

    const defs = el("defs");
    defs.append(arrowMarker("arrow-vec", "dial-head-vec"), arrowMarker("arrow-turn", "dial-head-turn"), arrowMarker("arrow-axis", "dial-head-axis"));
    svg.append(defs);
    svg.append(el("circle", { cx: 0, cy: 0, r: R, class: "dial-rim" }));
    svg.append(el("line", { x1: -R, y1: 0, x2: R, y2: 0, class: "dial-grid" }));
    svg.append(el("line", { x1: 0, y1: -R, x2: 0, y2: R, class: "dial-grid" }));
    // Screen axes, in a corner so they never cover the reference's labels:
    // +x to the right, +y the way the chosen y-axis points.
    const down = yAxis === "down";
    const ox = -136;
    const oy = down ? -136 : 136;
    const oyEnd = down ? oy + 28 : oy - 28;
    svg.append(el("line", { x1: ox, y1: oy, x2: ox + 28, y2: oy, class: "dial-axis", "marker-end": "url(#arrow-axis)" }));
    svg.append(el("line", { x1: ox, y1: oy, x2: ox, y2: oyEnd, class: "dial-axis", "marker-end": "url(#arrow-axis)" }));
    svg.append(el("text", { x: ox + 34, y: oy + 4, class: "dial-axis-label" }, "+x"));
    svg.append(el("text", { x: ox + 6, y: oyEnd + (down ? 10 : -2), class: "dial-axis-label" }, down ? "+y down" : "+y up"));

    if (ref) {
      const zero = ref.zero;
      const plus = ref.plus90;
      const flip = (u) => [-u[0], -u[1]];
      const cw = ref.turn === "cw";
      const signed = (d ? d.range : $("range").value) === "signed";
      svg.append(el("line", { x1: 0, y1: 0, x2: zero[0] * R, y2: zero[1] * R, class: "dial-zero" }));
      const ring = [
        [zero, "0°", "dial-zero-label"],
        [plus, signed ? "+90°" : "90°", "dial-turn-label"],
        [flip(zero), "180°", "dial-ring-label"],
        [flip(plus), signed ? "−90°" : "270°", "dial-ring-label"],
      ];
      for (const [u, text, cls] of ring) {
        const p = labelAt(u, R + 19);
        svg.append(el("text", { x: p[0], y: p[1], class: cls, "text-anchor": "middle", "dominant-baseline": "central" }, text));
        svg.append(el("line", { x1: u[0] * (R - 6), y1: u[1] * (R - 6), x2: u[0] * R, y2: u[1] * R, class: "dial-tick" }));
      }
      const rt = 0.3 * R;
      svg.append(el("path", { d: `M${at(zero, rt)} A${rt},${rt} 0 0 ${sweep(cw)} ${at(plus, rt)}`, class: "dial-turn", "marker-end": "url(#arrow-turn)" }));
    }

    if (d && d.screen.vector) {
      const s = d.screen;
      const theta = d.direction_deg;
      const ra = 0.58 * R;
      // Positive angles turn the reference's way; negative ones the other way.
      const cw = (s.turn === "cw") === (theta >= 0);
      const large = Math.abs(theta) > 180 ? 1 : 0;
      if (Math.abs(theta) >= 0.5) {
        svg.append(el("path", { d: `M0,0 L${at(s.zero, ra)} A${ra},${ra} 0 ${large} ${sweep(cw)} ${at(s.vector, ra)} Z`, class: "dial-angle" }));
        const h = labelAt(s.half, ra + 18);
        svg.append(el("text", { x: h[0], y: h[1], class: "dial-angle-label", "text-anchor": "middle", "dominant-baseline": "central" }, deg(theta, 1)));
      }
      const tip = 0.9 * R;
      svg.append(el("line", { x1: 0, y1: 0, x2: s.vector[0] * tip, y2: s.vector[1] * tip, class: "dial-vector", "marker-end": "url(#arrow-vec)" }));
    } else if (d) {
      svg.append(el("circle", { cx: 0, cy: 0, r: 6, class: "dial-still" }));
      svg.append(el("text", { x: 0, y: 24, class: "dial-still-label", "text-anchor": "middle" }, "no motion"));
    }
    svg.append(el("circle", { cx: 0, cy: 0, r: 3, class: "dial-still" }));
  }

  const labelAt = (u, r) => [(u[0] * r).toFixed(2), (u[1] * r).toFixed(2)];

  // --- wiring ------------------------------------------------------------------------

  // A link to a help topic (or to an entry inside one) unfolds it.
  function openHelpTopic() {
    const id = decodeURIComponent(window.location.hash.slice(1));
    const target = id && document.getElementById(id);
    const topic = target && target.closest("details");
    if (!topic || topic.open) return;
    topic.open = true;
    target.scrollIntoView();
  }

  function setValues(values) {
    for (const [id, v] of Object.entries(values)) $(id).value = v;
  }

  function syncHints() {
    $("dy-hint").textContent = $("y-axis").value === "down"
      ? "Positive = down (image coordinates)"
      : "Positive = up (math coordinates)";
  }

  function reset() {
    clearTimeout(timer);
    setValues(DEFAULTS);
    touched.clear();
    left.clear();
    showErrors({}, true);
    $("copy-status").textContent = "";
    syncHints();
    seq += 1;
    clearResults();
  }

  function init() {
    HINTS.dt = $("dt-hint").textContent;
    $("form").addEventListener("submit", (e) => {
      e.preventDefault();
      update(true, true);
    });
    for (const id of TEXT_INPUTS) {
      $(id).addEventListener("input", () => {
        touched.add(id);
        // Δt and the frame rate are two ways to say one thing: typing one clears the other.
        const other = id === "dt" ? "fps" : id === "fps" ? "dt" : null;
        if (other && $(id).value.trim() !== "") $(other).value = "";
        $("copy-status").textContent = "";
        later();
      });
      $(id).addEventListener("blur", () => {
        if ($(id).value.trim() === "") return;
        touched.add(id);
        left.add(id);
        const { errors } = readForm(); // an unfinished number is an error once you leave it
        if (errors[id]) showError(id, errors[id]);
      });
    }
    for (const id of ["reference", "y-axis", "range"]) {
      $(id).addEventListener("change", () => {
        syncHints();
        if (!last) drawDial(null);
        update(false);
      });
    }
    $("reset").addEventListener("click", reset);
    $("copy").addEventListener("click", copyResults);
    for (const [id, values] of Object.entries(EXAMPLES)) {
      $(id).addEventListener("click", () => {
        setValues({ ...DEFAULTS, ...values });
        syncHints();
        update(true, true);
      });
    }
    syncHints();
    clearResults();
    openHelpTopic();
    window.addEventListener("hashchange", openHelpTopic);
    fetch("/api/v1/info")
      .then((r) => r.json())
      .then((info) => {
        references = info.references;
        if (!last) drawDial(null);
      })
      .catch(() => {});
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
