// flowdir analysis page. The server computes everything (POST /api/v1/flow for two
// images; /api/v1/uploads and /api/v1/jobs for a video, with progress as server-sent
// events); this script reads the form, draws the region on the first frame and shows
// what the server answers.
"use strict";

(() => {
  const $ = (id) => document.getElementById(id);

  // API field → the input its message belongs next to.
  const INPUT_OF = {
    file: "video-file", upload: "video-file", frame0: "image0", frame1: "image1",
    fps: "pair-fps", roi: "roi", expect: "expect", method: "method", reference: "reference",
    start: "start", end: "end", step: "step", smooth: "smooth", m_per_px: "m-per-px",
    params: "method", line: "line",
  };
  const ERROR_BOXES = ["video-file", "image0", "image1", "pair-fps", "roi", "expect", "method",
    "reference", "start", "end", "step", "smooth", "m-per-px", "line"];
  const SAMPLE_TOLERANCE = "30";
  const NUMBER = /^[+-]?(\d+(\.\d*)?|\.\d+)(e[+-]?\d+)?$/i;

  const state = {
    source: "sample",
    upload: null, // {id, info} of the uploaded video
    uploading: false,
    sample: null, // the sample's info
    images: [null, null],
    frame: null, // the image the region is drawn on, and its size in frame pixels
    roi: null, // {x, y, w, h} in frame pixels
    lines: [], // counting lines [{name, x1, y1, x2, y2}] in frame pixels
    lineMode: false, // a drag on the frame draws a counting line, not the region
    job: null, // {id, events}
    abort: null,
    results: null,
    prefilled: false, // the expected direction is the sample's truth, not the user's
  };

  // --- formatting ------------------------------------------------------------------

  const minus = (s) => s.replace(/^-/, "−");
  function num(v, digits = 4) {
    if (v === null || v === undefined || !Number.isFinite(v)) return "—";
    return minus(String(Number(v.toPrecision(digits))));
  }
  function deg(v, decimals = 2) {
    if (v === null || v === undefined || !Number.isFinite(v)) return "—";
    const s = v.toFixed(decimals);
    return minus(Number(s) === 0 ? (0).toFixed(decimals) : s) + "°";
  }
  const secs = (v) => `${v.toFixed(2)} s`;
  function html(tag, cls, text) {
    const node = document.createElement(tag);
    if (cls) node.className = cls;
    if (text !== undefined) node.textContent = text;
    return node;
  }
  function referenceName(value) {
    const option = $("reference").querySelector(`option[value="${value}"]`);
    return option ? option.textContent : value;
  }

  // --- messages ----------------------------------------------------------------------

  function clearErrors() {
    for (const id of ERROR_BOXES) showError(id, "");
    formError("");
  }
  function showError(id, message) {
    const box = $(`${id}-error`);
    box.textContent = message;
    box.hidden = !message;
    const input = $(id === "expect" ? "expect-dir" : id);
    if (input) input.setAttribute("aria-invalid", message ? "true" : "false");
  }
  function formError(text) {
    $("form-error").textContent = text;
    $("form-error").hidden = !text;
  }
  function serverError(answer) {
    const field = (answer.field || "").replace(/^options\./, "");
    const id = INPUT_OF[field];
    if (id) {
      showError(id, answer.message);
      if (id === "video-file" || id === "image0" || id === "image1") {
        $(`pane-${state.source}`).scrollIntoView({ block: "nearest" });
      }
    } else {
      formError(answer.message || "The server could not do this.");
    }
  }
  async function answerOf(response) {
    return response.json().catch(() => ({ message: `The server answered ${response.status} ${response.statusText}.` }));
  }

  // --- the source and its first frame ---------------------------------------------------

  function setSource(source) {
    state.source = source;
    for (const name of ["sample", "video", "images"]) $(`pane-${name}`).hidden = name !== source;
    $("video-options").hidden = source === "images";
    clearErrors();
    clearFrame();
    if (source === "sample") loadSample();
    else if (source === "video" && state.upload) showUpload(state.upload);
    else if (source === "images" && state.images[0]) previewImage(state.images[0]);
  }

  async function loadSample() {
    try {
      if (!state.sample) {
        const r = await fetch("/api/v1/uploads/sample");
        if (!r.ok) throw new Error((await answerOf(r)).message);
        state.sample = await r.json();
      }
    } catch (err) {
      formError(`Could not load the sample clip (${err.message}).`);
      return;
    }
    if (state.source !== "sample") return;
    if (!$("expect-dir").value && !$("expect-tol").value) state.prefilled = true;
    if (state.prefilled) prefillExpect();
    showUpload(state.sample);
  }

  // The sample's true forward direction in the chosen reference, as the calculator
  // (POST /api/v1/motion) gives it for its displacement per frame.
  async function prefillExpect() {
    const [dx, dy] = state.sample.truth.velocity_px_per_frame;
    const reference = $("reference").value;
    try {
      const r = await fetch("/api/v1/motion", {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ dx, dy, reference }),
      });
      const m = await r.json();
      if (!r.ok || !state.prefilled || $("reference").value !== reference) return;
      $("expect-dir").value = m.direction_deg.toFixed(2);
      $("expect-tol").value = SAMPLE_TOLERANCE;
    } catch {
      // no prefill then; the fields stay as they are
    }
  }

  function describe(info) {
    const parts = [`${info.filename}`, `${info.width} × ${info.height} px`];
    if (info.fps) parts.push(`${num(info.fps, 4)} fps`);
    if (info.duration_s) parts.push(secs(info.duration_s));
    if (info.frames) parts.push(`${info.frames} frames`);
    return parts.join(" · ");
  }

  function showUpload(info) {
    $("source-info").textContent = describe(info);
    loadFrame(info.preview, info.width, info.height);
  }

  function uploadVideo(file) {
    state.upload = null;
    clearFrame();
    showError("video-file", "");
    formError("");
    forgetResults();
    $("upload-status").hidden = false;
    $("upload-progress").value = 0;
    $("upload-text").textContent = `Uploading ${file.name} …`;
    state.uploading = true;
    const xhr = new XMLHttpRequest();
    xhr.addEventListener("loadend", () => { state.uploading = false; });
    xhr.open("POST", "/api/v1/uploads");
    xhr.responseType = "json";
    xhr.upload.addEventListener("progress", (e) => {
      if (e.lengthComputable) $("upload-progress").value = e.loaded / e.total;
    });
    xhr.addEventListener("load", () => {
      $("upload-status").hidden = true;
      const answer = xhr.response || { message: `The server answered ${xhr.status}.` };
      if (xhr.status !== 201) {
        forgetResults(); // a job that ended during the upload must not look like this file's results
        showError("video-file", answer.message);
        return;
      }
      state.upload = answer;
      if (state.source === "video") showUpload(answer);
    });
    xhr.addEventListener("error", () => {
      $("upload-status").hidden = true;
      showError("video-file", "The upload failed: is the flowdir server still running?");
    });
    const body = new FormData();
    body.append("file", file);
    xhr.send(body);
  }

  function previewImage(file) {
    const url = URL.createObjectURL(file);
    const img = new Image();
    img.addEventListener("load", () => {
      $("source-info").textContent = `${file.name} · ${img.naturalWidth} × ${img.naturalHeight} px`;
      setFrame(img, img.naturalWidth, img.naturalHeight);
    });
    img.addEventListener("error", () => {
      $("source-info").textContent = `${file.name}: this browser cannot show it; type the region as x,y,w,h if you need one.`;
    });
    img.src = url;
  }

  function loadFrame(url, width, height) {
    const img = new Image();
    img.addEventListener("load", () => setFrame(img, width, height));
    img.src = url;
  }

  function clearFrame() {
    state.frame = null;
    $("roi-wrap").hidden = true;
    $("source-info").textContent = "";
  }

  function setFrame(img, width, height) {
    state.frame = { img, width, height };
    const canvas = $("roi-canvas");
    canvas.width = width;
    canvas.height = height;
    $("roi-wrap").hidden = false;
    readRoi();
    drawFrame();
  }

  // --- the region of interest ---------------------------------------------------------------

  function drawFrame() {
    const f = state.frame;
    if (!f) return;
    const canvas = $("roi-canvas");
    const ctx = canvas.getContext("2d");
    ctx.drawImage(f.img, 0, 0, f.width, f.height);
    drawLines(ctx, state.lines, f.width / canvas.getBoundingClientRect().width || 1);
    const r = state.roi;
    if (!r) return;
    ctx.save();
    ctx.fillStyle = "rgba(15, 23, 42, 0.5)";
    ctx.beginPath();
    ctx.rect(0, 0, f.width, f.height);
    ctx.rect(r.x, r.y, r.w, r.h);
    ctx.fill("evenodd"); // darken what lies outside the region
    const px = f.width / canvas.getBoundingClientRect().width || 1; // one screen pixel
    ctx.lineWidth = 2 * px;
    ctx.strokeStyle = "#fbbf24";
    ctx.strokeRect(r.x, r.y, r.w, r.h);
    ctx.restore();
  }

  function drawLines(ctx, lines, px) {
    ctx.save();
    ctx.lineWidth = 3 * px;
    ctx.strokeStyle = "#22d3ee";
    ctx.fillStyle = "#22d3ee";
    ctx.font = `${Math.round(13 * px)}px sans-serif`;
    for (const ln of lines) {
      ctx.beginPath();
      ctx.moveTo(ln.x1, ln.y1);
      ctx.lineTo(ln.x2, ln.y2);
      ctx.stroke();
      ctx.fillText(ln.name, ln.x1 + 4 * px, ln.y1 + 14 * px);
    }
    ctx.restore();
  }

  const lineText = (ln) => `${ln.name}=${[ln.x1, ln.y1, ln.x2, ln.y2].map((v) => Math.round(v)).join(",")}`;

  function setLine(a, b) {
    const name = state.lines.length ? state.lines[state.lines.length - 1].name : "line1";
    const kept = state.lines.slice(0, -1);
    state.lines = [...kept, { name, x1: a[0], y1: a[1], x2: b[0], y2: b[1] }];
    $("line").value = state.lines.map(lineText).join("; ");
    showError("line", "");
    drawFrame();
  }

  function readLines() {
    const text = $("line").value.trim();
    state.lines = [];
    if (!text) {
      showError("line", "");
      return [];
    }
    const out = [];
    const parts = text.split(";").map((t) => t.trim()).filter(Boolean);
    for (const [i, part] of parts.entries()) {
      const m = part.match(/^(?:([^=,;]+)=)?(.*)$/);
      const name = (m[1] || `line${i + 1}`).trim();
      const nums = m[2].split(",").map((t) => t.trim());
      if (nums.length !== 4 || !nums.every((t) => NUMBER.test(t))) {
        showError("line", "Write a line as NAME=x1,y1,x2,y2: a name and four numbers of pixels");
        return "bad";
      }
      const [x1, y1, x2, y2] = nums.map(Number);
      const f = state.frame;
      if (f && [x1, x2].some((v) => v < 0 || v > f.width) || f && [y1, y2].some((v) => v < 0 || v > f.height)) {
        showError("line", `Line ${name} reaches outside the ${f.width} × ${f.height} px frame`);
        return "bad";
      }
      out.push({ name, x1, y1, x2, y2 });
    }
    showError("line", "");
    state.lines = out;
    return out;
  }

  function framePoint(e) {
    const canvas = $("roi-canvas");
    const box = canvas.getBoundingClientRect();
    const f = state.frame;
    const x = ((e.clientX - box.left) / box.width) * f.width;
    const y = ((e.clientY - box.top) / box.height) * f.height;
    return [Math.min(Math.max(x, 0), f.width), Math.min(Math.max(y, 0), f.height)];
  }

  function setRoi(a, b) {
    const x = Math.round(Math.min(a[0], b[0]));
    const y = Math.round(Math.min(a[1], b[1]));
    const w = Math.round(Math.max(a[0], b[0])) - x;
    const h = Math.round(Math.max(a[1], b[1])) - y;
    state.roi = w > 0 && h > 0 ? { x, y, w, h } : null;
    $("roi").value = state.roi ? `${x},${y},${w},${h}` : "";
    showError("roi", "");
    drawFrame();
  }

  function wireRoi() {
    const canvas = $("roi-canvas");
    let anchor = null;
    canvas.addEventListener("pointerdown", (e) => {
      if (!state.frame) return;
      anchor = framePoint(e);
      canvas.setPointerCapture(e.pointerId);
      e.preventDefault();
    });
    canvas.addEventListener("pointermove", (e) => {
      if (anchor && state.lineMode) setLine(anchor, framePoint(e));
      else if (anchor) setRoi(anchor, framePoint(e));
    });
    const finish = (e) => {
      if (!anchor) return;
      const end = framePoint(e);
      if (state.lineMode) {
        if (Math.hypot(end[0] - anchor[0], end[1] - anchor[1]) >= 2) setLine(anchor, end);
        anchor = null;
        state.lineMode = false;
        $("line-draw").setAttribute("aria-pressed", "false");
        return;
      }
      // a click without a drag clears the region
      if (Math.abs(end[0] - anchor[0]) < 2 && Math.abs(end[1] - anchor[1]) < 2) setRoi(anchor, anchor);
      else setRoi(anchor, end);
      anchor = null;
    };
    canvas.addEventListener("pointerup", finish);
    canvas.addEventListener("pointercancel", () => { anchor = null; });
    $("roi").addEventListener("input", () => {
      readRoi();
      drawFrame();
    });
    $("line").addEventListener("input", () => {
      readLines();
      drawFrame();
    });
    $("line-draw").addEventListener("click", () => {
      state.lineMode = !state.lineMode;
      $("line-draw").setAttribute("aria-pressed", String(state.lineMode));
      if (state.lineMode && readLines() !== "bad") {
        // a new line after those typed: its name is the next free lineN
        let k = state.lines.length + 1;
        while (state.lines.some((ln) => ln.name === `line${k}`)) k += 1;
        state.lines.push({ name: `line${k}`, x1: 0, y1: 0, x2: 0, y2: 0 });
      }
    });
    $("line-clear").addEventListener("click", () => {
      $("line").value = "";
      state.lineMode = false;
      $("line-draw").setAttribute("aria-pressed", "false");
      readLines();
      drawFrame();
    });
    $("roi-clear").addEventListener("click", () => {
      $("roi").value = "";
      readRoi();
      drawFrame();
    });
    window.addEventListener("resize", drawFrame);
  }

  function readRoi() {
    const text = $("roi").value.trim();
    state.roi = null;
    if (!text) {
      showError("roi", "");
      return null;
    }
    const parts = text.split(",").map((s) => s.trim());
    if (parts.length !== 4 || !parts.every((p) => /^\d+$/.test(p))) {
      showError("roi", "Write the region as x,y,w,h: four whole numbers of pixels");
      return "bad";
    }
    const [x, y, w, h] = parts.map(Number);
    if (w === 0 || h === 0) {
      showError("roi", "The region needs a width and a height above 0");
      return "bad";
    }
    const f = state.frame;
    if (f && (x >= f.width || y >= f.height)) {
      showError("roi", `The region starts outside the ${f.width} × ${f.height} px frame`);
      return "bad";
    }
    showError("roi", "");
    state.roi = { x, y, w, h };
    return state.roi;
  }

  // --- reading the options --------------------------------------------------------------------

  function number(id, what, { integer = false, min = null, positive = false } = {}) {
    const raw = $(id).value.trim().replace(/[\u2212\u2013]/g, "-");
    if (raw === "") return { empty: true };
    if (!NUMBER.test(raw) || (integer && !/^[+-]?\d+$/.test(raw))) {
      return { error: `“${$(id).value.trim()}” is not ${integer ? "a whole number" : "a number"} — enter ${what}` };
    }
    const value = Number(raw);
    if (positive && !(value > 0)) return { error: `${what[0].toUpperCase()}${what.slice(1)} must be greater than 0` };
    if (min !== null && value < min) return { error: `${what[0].toUpperCase()}${what.slice(1)} must be at least ${min}` };
    return { value };
  }

  function readForm() {
    const errors = {};
    const out = { method: $("method").value, reference: $("reference").value };
    if (readRoi() === "bad") errors.roi = $("roi-error").textContent;
    const dir = number("expect-dir", "the expected direction in degrees");
    const tol = number("expect-tol", "the tolerance in degrees", { positive: true });
    if (dir.error || tol.error) errors.expect = dir.error || tol.error;
    else if (!dir.empty) out.expect = `${dir.value}±${tol.empty ? 30 : tol.value}`;
    else if (!tol.empty) errors.expect = "Give the expected direction too, or clear the tolerance";
    if (state.source === "images") {
      if (!state.images[0]) errors.image0 = "Choose the first image";
      if (!state.images[1]) errors.image1 = "Choose the second image";
      const fps = number("pair-fps", "the frame rate", { positive: true });
      if (fps.error) errors["pair-fps"] = fps.error;
      else if (!fps.empty) out.fps = fps.value;
      if (state.roi) out.roi = `${state.roi.x},${state.roi.y},${state.roi.w},${state.roi.h}`;
      return { out, errors };
    }
    if (state.source === "video" && !state.upload) {
      errors["video-file"] = state.uploading
        ? "Wait until the upload has finished"
        : "Choose a video file (one the server can read)";
    }
    const scale = Number($("scale").value);
    if (state.roi) {
      // regions and lines are in pixels of the source's frame, whatever the resize
      const r = state.roi;
      out.roi = `roi=${r.x},${r.y},${r.w},${r.h}`;
    }
    const lines = readLines();
    if (lines === "bad") errors.line = $("line-error").textContent;
    else if (lines.length) out.line = lines.map(lineText);
    if (scale !== 1) out.scale = scale;
    const fields = [
      ["start", "start", "the start in seconds", { min: 0 }],
      ["end", "end", "the end in seconds", { positive: true }],
      ["step", "step", "how many frames apart", { integer: true, min: 1 }],
      ["smooth", "smooth", "the pairs to smooth over", { integer: true, min: 1 }],
      ["m-per-px", "m_per_px", "metres per pixel", { positive: true }],
    ];
    for (const [id, key, what, opts] of fields) {
      const v = number(id, what, opts);
      if (v.error) errors[id] = v.error;
      else if (!v.empty) out[key] = v.value;
    }
    if (out.start !== undefined && out.end !== undefined && out.end <= out.start) {
      errors.end = "Stop must be after start";
    }
    out.camera = $("camera").value;
    out.compensate = $("compensate").checked;
    out.annotate = $("annotate").checked;
    return { out, errors };
  }

  // --- running ----------------------------------------------------------------------------------

  function busy(on, text = "") {
    $("start-button").disabled = on;
    $("cancel-button").hidden = !on;
    $("job-status").hidden = !on && !text;
    $("job-text").textContent = text;
  }

  function progressTo(fraction) {
    const bar = $("job-progress");
    if (fraction === null) bar.removeAttribute("value"); // indeterminate
    else bar.value = fraction;
  }

  async function start() {
    clearErrors();
    const { out, errors } = readForm();
    if (Object.keys(errors).length) {
      for (const [id, message] of Object.entries(errors)) showError(id, message);
      return;
    }
    clearResults();
    if (state.source === "images") await runPair(out);
    else await runVideo(out);
  }

  async function runPair(options) {
    const body = new FormData();
    body.append("frame0", state.images[0]);
    body.append("frame1", state.images[1]);
    for (const [k, v] of Object.entries(options)) body.append(k, String(v));
    body.append("pictures", "true");
    state.abort = new AbortController();
    busy(true, "Computing the flow …");
    progressTo(null);
    let r;
    try {
      r = await fetch("/api/v1/flow", { method: "POST", body, signal: state.abort.signal });
    } catch (err) {
      busy(false, err.name === "AbortError" ? "Cancelled." : "");
      if (err.name !== "AbortError") formError(`Could not reach the flowdir server (${err.message}).`);
      return;
    }
    const answer = await answerOf(r);
    if (!r.ok) {
      busy(false);
      serverError(answer);
      return;
    }
    progressTo(1);
    busy(false, `Done in ${num(answer.ms, 3)} ms of flow.`);
    renderPair(answer, options);
  }

  async function runVideo(options) {
    const body = new FormData();
    body.append("upload", state.source === "sample" ? "sample" : state.upload.id);
    body.append("options", JSON.stringify(options));
    busy(true, "Starting …");
    progressTo(0);
    let r;
    try {
      r = await fetch("/api/v1/jobs", { method: "POST", body });
    } catch (err) {
      busy(false);
      formError(`Could not reach the flowdir server (${err.message}).`);
      return;
    }
    const job = await answerOf(r);
    if (r.status !== 202) {
      busy(false);
      serverError(job);
      return;
    }
    follow(job, options);
  }

  function follow(job, options) {
    const events = new EventSource(`/api/v1/jobs/${job.id}/events`);
    state.job = { id: job.id, events };
    const update = (j) => {
      progressTo(j.progress);
      const pct = `${Math.round(100 * j.progress)}%`;
      $("job-text").textContent = j.state === "queued" ? "Waiting for an earlier job …" : `${pct} · ${j.message || j.state}`;
    };
    events.addEventListener("progress", (e) => update(JSON.parse(e.data)));
    events.addEventListener("end", (e) => {
      events.close();
      finished(JSON.parse(e.data), options);
    });
    events.addEventListener("error", () => {
      // The stream broke (server restarted?): ask once what became of the job.
      if (events.readyState === EventSource.CLOSED) poll(job.id, options);
    });
  }

  async function poll(id, options) {
    try {
      const r = await fetch(`/api/v1/jobs/${id}`);
      const j = await answerOf(r);
      if (!r.ok) throw new Error(j.message);
      if (j.done) finished(j, options);
      else setTimeout(() => poll(id, options), 500);
    } catch (err) {
      busy(false);
      formError(`Lost the job: ${err.message}`);
    }
  }

  async function finished(job, options) {
    state.job = null;
    if (job.state === "cancelled") {
      busy(false, "Cancelled.");
      return;
    }
    if (job.state !== "succeeded") {
      busy(false);
      formError(job.error ? `The analysis failed: ${job.error}` : `The job ended as ${job.state}.`);
      return;
    }
    progressTo(1);
    const r = await fetch(`/api/v1/jobs/${job.id}/results`);
    const res = await answerOf(r);
    if (!r.ok) {
      busy(false);
      formError(res.message);
      return;
    }
    const s = res.summary;
    if (!s.pairs) {
      busy(false);
      formError("No pair of frames was analysed: the video (or the chosen time range) holds fewer than two frames.");
      return;
    }
    busy(false, `Done: ${s.pairs} pairs in ${num(s.seconds, 3)} s (${num(s.fps_processed, 3)} pairs/s).`);
    renderVideo(res, options);
  }

  async function cancel() {
    if (state.abort) state.abort.abort();
    if (!state.job) return;
    $("job-text").textContent = "Cancelling …";
    await fetch(`/api/v1/jobs/${state.job.id}`, { method: "DELETE" }).catch(() => {});
  }

  // --- results ---------------------------------------------------------------------------------

  function clearResults() {
    state.results = null;
    $("results-empty").hidden = false;
    $("results-body").hidden = true;
    if (window.Plotly) window.Plotly.purge($("timeline"));
    $("timeline-figure").hidden = true;
    $("alerts").hidden = true;
    $("objects").hidden = true;
    $("lines").hidden = true;
    $("downloads").hidden = true;
    for (const id of ["pic-color", "pic-arrows", "pic-rose"]) $(id).removeAttribute("src");
  }

  // A new file was chosen: what is on screen belongs to the previous source. A job still
  // running keeps its results (they arrive for the source it was started on).
  function forgetResults() {
    if (state.job || $("start-button").disabled) return;
    clearResults();
    busy(false);
  }

  function headline({ direction, words, reference, speed, unit, coherence, extraLabel, extra }) {
    $("results-empty").hidden = true;
    $("results-body").hidden = false;
    const d = $("result-direction");
    d.classList.toggle("undefined", direction === null);
    d.textContent = direction === null ? "undefined — nothing moved" : deg(direction);
    $("result-words").textContent = words;
    $("result-reference").textContent = `${referenceName(reference)} · y-axis down (image coordinates)`;
    $("result-speed").replaceChildren(document.createTextNode(num(speed)), html("span", "unit-s", ` ${unit}`));
    $("result-coherence").textContent = num(coherence, 3);
    $("result-extra-label").textContent = extraLabel;
    $("result-extra").textContent = extra;
  }

  function expectedText(expect, deviation, within, alerts) {
    if (!expect) return "";
    const [c, t] = expect.split("±");
    const base = `Expected ${c}° ± ${t}°`;
    if (alerts !== undefined) return `${base}: ${alerts === 0 ? "no alert" : alerts === 1 ? "1 alert" : `${alerts} alerts`}.`;
    if (deviation === null) return `${base}: nothing moved.`;
    return `${base}: ${deg(deviation, 1)} away — ${within ? "within" : "OUTSIDE"} the tolerance.`;
  }

  function setExpected(text, bad) {
    const box = $("result-expected");
    box.textContent = text;
    box.hidden = !text;
    box.classList.toggle("bad", Boolean(bad));
  }

  function showPictures(urls, note) {
    for (const key of ["color", "arrows", "rose"]) {
      const img = $(`pic-${key}`);
      if (urls[key]) img.src = urls[key];
      // a data URL cannot be opened in a new tab; a server file can
      if (urls[key] && !urls[key].startsWith("data:")) $(`link-${key}`).href = urls[key];
      else $(`link-${key}`).removeAttribute("href");
      img.closest("figure").hidden = !urls[key];
    }
    $("pictures-note").textContent = note;
  }

  function downloads(items) {
    const list = $("download-list");
    list.replaceChildren();
    for (const [kind, text, href, filename] of items) {
      const a = html("a", "", text);
      a.href = href;
      a.download = filename;
      a.dataset.kind = kind;
      const li = html("li");
      li.append(a);
      list.append(li);
    }
    $("downloads").hidden = !items.length;
  }

  function renderPair(a, options) {
    state.results = a;
    const unit = a.speed_unit;
    headline({
      direction: a.dominant_direction_deg,
      words: a.dominant_direction_deg === null ? "No pixel moved more than the noise floor." : `${a.description} · ${a.compass}`,
      reference: a.reference,
      speed: a.speed,
      unit,
      coherence: a.coherence,
      extraLabel: "Vx, Vy",
      extra: `${num(a.vx)}, ${num(a.vy)} ${unit}`,
    });
    const e = a.expected;
    setExpected(e ? expectedText(options.expect, e.deviation_deg, e.within) : "", e && !e.within);
    $("result-problem").hidden = true;
    const where = a.roi ? `inside the region ${a.roi.rect.join(",")}` : "over the whole image";
    $("result-note").textContent = `${a.width} × ${a.height} px, ${where}; ${num(100 * a.moving_fraction, 3)}% of the pixels move · method ${a.method}`;
    showPictures(a.pictures || {}, "");
    const json = URL.createObjectURL(new Blob([JSON.stringify(a, null, 2)], { type: "application/json" }));
    downloads([
      ["json", "Numbers (JSON)", json, "flowdir-pair.json"],
      ["color", "Flow picture (PNG)", a.pictures.color, "flowdir-color.png"],
      ["arrows", "Arrows picture (PNG)", a.pictures.arrows, "flowdir-arrows.png"],
      ["rose", "Rose plot (PNG)", a.pictures.rose, "flowdir-rose.png"],
    ]);
  }

  function renderVideo(res, options) {
    state.results = res;
    const s = res.summary;
    const scope = options.roi ? "roi" : "frame";
    const focus = scope === "frame" ? s : s.regions[scope];
    const events = res.events.filter((e) => e.scope === scope);
    const speedText = (x) => `${num(x.speed)} ${x.speed_unit}` + (x.speed_m_s !== undefined ? ` (${num(x.speed_m_s)} m/s)` : "");
    headline({
      direction: focus.dominant_direction_deg,
      words: focus.dominant_direction_deg === null
        ? "Nothing moved."
        : `${focus.compass} · moving ${num(100 * focus.moving_share, 3)}% of the time`,
      reference: s.reference,
      speed: focus.speed,
      unit: focus.speed_unit,
      coherence: focus.coherence,
      extraLabel: "Alerts",
      extra: options.expect ? String(events.length) : "— (no expected direction)",
    });
    if (s.speed_m_s !== undefined && scope === "frame") {
      $("result-speed").append(html("span", "unit-s", ` = ${num(s.speed_m_s)} m/s`));
    }
    setExpected(options.expect ? expectedText(options.expect, null, null, events.length) : "", events.length > 0);
    const problem = $("result-problem");
    problem.hidden = !s.problem;
    problem.textContent = s.problem ? `The video broke off: ${s.problem}. The results before it are shown.` : "";
    let note = `${s.pairs} pairs over ${secs(s.duration_s)} of ${s.source} · method ${s.method}`;
    if (typeof s.still_s === "number") note += ` · still ${secs(s.still_s)}`;
    if (s.streams) note += ` · ${s.streams}`;
    if (scope !== "frame") note = `Inside the region. Whole frame: ${deg(s.dominant_direction_deg)}, ${speedText(s)}. ${note}`;
    $("result-note").textContent = note;
    drawTimeline(s.timeline[scope], events, focus.speed_unit);
    alertsTable(events);
    linesTable(s.lines || [], s.flux || []);
    objectsTable(s.tracks || [], s.lines || [], s.speed_unit);
    const files = res.files;
    const p = s.pictures;
    showPictures(
      { color: files["color.png"], arrows: files["arrows.png"], rose: files["rose.png"] },
      p ? `Pictures of the most active pair: t = ${secs(p.t)} to ${secs(p.t + p.dt)} (${deg(p.direction_deg)}, ${num(p.speed)} ${p.speed_unit}).` : "",
    );
    const id = res.job.id;
    const stem = (res.job.filename || "video").replace(/\.[^.]*$/, "");
    const items = [
      ["csv", "Rows (CSV)", `/api/v1/jobs/${id}/results?format=csv`, `${stem}-flowdir.csv`],
      ["json", "Everything (JSON)", `/api/v1/jobs/${id}/results`, `${stem}-flowdir.json`],
    ];
    if (files["objects.csv"]) items.push(["objects", "Moving objects (CSV)", files["objects.csv"], `${stem}-objects.csv`]);
    if (files["counts.csv"]) items.push(["counts", "Line counts (CSV)", files["counts.csv"], `${stem}-counts.csv`]);
    if (files["annotated.mp4"]) items.push(["video", "Annotated video (MP4)", files["annotated.mp4"], `${stem}-annotated.mp4`]);
    if (files["timeline.png"]) items.push(["timeline", "Timeline (PNG)", files["timeline.png"], `${stem}-timeline.png`]);
    downloads(items);
  }

  function alertsTable(events) {
    const body = $("alerts-table").querySelector("tbody");
    body.replaceChildren();
    for (const e of events) {
      const tr = html("tr");
      for (const cell of [secs(e.start), e.end === null ? "the end" : secs(e.end), deg(e.direction_deg, 1),
        num(e.speed), deg(e.max_deviation_deg, 1)]) {
        tr.append(html("td", "", cell));
      }
      body.append(tr);
    }
    $("alerts").hidden = !events.length;
  }

  function linesTable(lines, flux) {
    const body = $("lines-table").querySelector("tbody");
    body.replaceChildren();
    for (const ln of lines) {
      const fl = (flux.find((f) => f.name === ln.name) || {}).headings || [];
      ln.crossings.forEach((c, i) => {
        const tr = html("tr");
        const f = fl[i] ? `${num(fl[i].px2_per_s)} px²/s` : "—";
        for (const cell of [ln.name, `→ ${deg(c.heading_deg, 0)}`, String(c.count), f]) tr.append(html("td", "", cell));
        body.append(tr);
      });
    }
    $("lines").hidden = !lines.length;
  }

  function objectsTable(tracks, lines, unit) {
    const body = $("objects-table").querySelector("tbody");
    body.replaceChildren();
    for (const t of tracks) {
      const tr = html("tr");
      const crossed = (t.crossed || []).join(", ") || "—";
      for (const cell of [`#${t.id}`, `${secs(t.t_start)} – ${secs(t.t_end)}`,
        t.direction_deg === null ? "—" : deg(t.direction_deg, 1),
        t.speed === null ? "—" : `${num(t.speed)} ${unit}`, crossed]) {
        tr.append(html("td", "", cell));
      }
      body.append(tr);
    }
    $("objects").hidden = !tracks.length;
    if (tracks.length) drawTracks(tracks, lines);
  }

  // The tracks' paths and last boxes over the first frame (source pixels).
  function drawTracks(tracks, lines) {
    const canvas = $("tracks-canvas");
    const f = state.frame;
    const fig = canvas.closest("figure");
    fig.hidden = !f;
    if (!f) return;
    canvas.width = f.width;
    canvas.height = f.height;
    const ctx = canvas.getContext("2d");
    ctx.drawImage(f.img, 0, 0, f.width, f.height);
    const px = Math.max(1, f.width / 640);
    drawLines(ctx, lines.map((l) => ({ name: l.name, x1: l.x1, y1: l.y1, x2: l.x2, y2: l.y2 })), px);
    const colours = ["#f97316", "#a3e635", "#e879f9", "#facc15", "#60a5fa", "#f87171"];
    tracks.forEach((t, i) => {
      const c = colours[i % colours.length];
      ctx.save();
      ctx.strokeStyle = c;
      ctx.fillStyle = c;
      ctx.lineWidth = 2 * px;
      const pts = t.path || [];
      if (pts.length) {
        ctx.beginPath();
        pts.forEach(([x, y], k) => (k ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
        ctx.stroke();
      }
      if (t.box) {
        ctx.strokeRect(...t.box);
        ctx.font = `${Math.round(12 * px)}px sans-serif`;
        ctx.fillText(`#${t.id}`, t.box[0], Math.max(10 * px, t.box[1] - 3 * px));
      }
      ctx.restore();
    });
  }

  function drawTimeline(ch, events, unit) {
    const fig = $("timeline-figure");
    fig.hidden = false;
    const box = $("timeline");
    if (!window.Plotly) {
      box.replaceChildren(html("p", "muted", "Chart unavailable (plotly.min.js did not load)."));
      return;
    }
    const traces = [
      { x: ch.t, y: ch.direction_deg, type: "scatter", mode: "markers", name: "direction", marker: { size: 5, color: "#1d4ed8" }, xaxis: "x", yaxis: "y", hovertemplate: "t = %{x:.2f} s: %{text}<extra></extra>", text: ch.direction_deg.map((v) => deg(v, 1)) },
    ];
    if (ch.smoothed_deg) {
      traces.push({ x: ch.t, y: ch.smoothed_deg, type: "scatter", mode: "lines", name: "smoothed", line: { color: "#c2410c", width: 1.5 }, connectgaps: false, xaxis: "x", yaxis: "y", hoverinfo: "skip" });
    }
    traces.push({ x: ch.t, y: ch.speed, type: "scatter", mode: "lines", name: "speed", line: { color: "#0f766e", width: 1.8 }, xaxis: "x", yaxis: "y2", hovertemplate: `t = %{x:.2f} s: %{y:.4g} ${unit}<extra></extra>` });
    const last = ch.t.length ? ch.t[ch.t.length - 1] : 0;
    const shapes = events.map((e) => ({
      type: "rect", xref: "x", yref: "paper", x0: e.start, x1: e.end === null ? last : e.end, y0: 0, y1: 1,
      fillcolor: "rgba(220, 38, 38, 0.14)", line: { width: 0 }, layer: "below",
    }));
    const layout = {
      height: 340,
      margin: { l: 64, r: 12, t: 10, b: 44 },
      font: { family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size: 12, color: "#16191f" },
      paper_bgcolor: "rgba(0,0,0,0)",
      plot_bgcolor: "rgba(0,0,0,0)",
      showlegend: true,
      legend: { orientation: "h", x: 0, y: 1.08 },
      xaxis: { anchor: "y2", title: { text: "time (s)" }, gridcolor: "#eef0f3", zeroline: false },
      yaxis: { domain: [0.5, 1], range: [ch.center_deg - 180, ch.center_deg + 180], tickvals: ch.ticks_deg, ticktext: ch.tick_labels, title: { text: "direction" }, gridcolor: "#eef0f3", zeroline: false },
      yaxis2: { domain: [0, 0.4], title: { text: `speed (${unit})` }, rangemode: "tozero", gridcolor: "#eef0f3" },
      shapes,
    };
    window.Plotly.react(box, traces, layout, { displayModeBar: false, responsive: true });
  }

  // --- methods list ------------------------------------------------------------------------------

  function fillMethods(methods) {
    const select = $("method");
    const chosen = select.value;
    const presets = html("optgroup");
    presets.label = "Presets";
    const single = html("optgroup");
    single.label = "Methods";
    for (const m of methods) {
      const option = html("option", "", m.measured ? `${m.name} — EPE ${num(m.measured.epe, 2)} px, ${num(m.measured.ms, 2)} ms` : m.name);
      option.value = m.name;
      option.title = m.summary;
      (m.family === "preset" ? presets : single).append(option);
    }
    select.replaceChildren(presets, single);
    select.value = chosen;
  }

  // --- wiring ------------------------------------------------------------------------------------

  function init() {
    for (const input of document.querySelectorAll('input[name="source"]')) {
      input.addEventListener("change", () => input.checked && setSource(input.value));
    }
    $("video-file").addEventListener("change", () => {
      const file = $("video-file").files[0];
      if (file) uploadVideo(file);
    });
    for (const [i, id] of [[0, "image0"], [1, "image1"]]) {
      $(id).addEventListener("change", () => {
        state.images[i] = $(id).files[0] || null;
        showError(id, "");
        if (i === 0 && state.images[0]) previewImage(state.images[0]);
      });
    }
    for (const id of ["expect-dir", "expect-tol"]) {
      $(id).addEventListener("input", () => { state.prefilled = false; });
    }
    $("reference").addEventListener("change", () => {
      if (state.prefilled && state.source === "sample" && state.sample) prefillExpect();
    });
    $("start-button").addEventListener("click", start);
    $("cancel-button").addEventListener("click", cancel);
    wireRoi();
    fetch("/api/v1/info")
      .then((r) => r.json())
      .then((info) => fillMethods(info.methods || []))
      .catch(() => {});
    const checked = document.querySelector('input[name="source"]:checked');
    setSource(checked ? checked.value : "sample");
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
