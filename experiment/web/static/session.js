/* morphlab browser session (experiment/web): jsPsych 8 shows the protocol's pages; its study (the backend) plans
   the trials and stores every answer before the next page shows.

   Two backends answer the same calls (start, begin, next, movie, answer, done, finish) with the same replies:
   the server's API (session serve, below), or the one a page loaded before this script puts in
   window.morphlabBackend (session-jatos.js: JATOS, session export-web), a function of this script's helpers.
   Everything else (the pages, the movies' preloading and timing, the rating pages, the keys) is this script's.

   Safety: the page never builds markup from what a participant typed (answers are read from form fields, sent as
   JSON and put back with .value); the protocol's texts are escaped (esc) before they become markup. Every request
   goes to this page's own server (relative URLs); movies are fetched whole before their trial and played from a
   blob: URL. */
"use strict";

(() => {
  const display = document.getElementById("ml-display");
  const banner = document.getElementById("ml-banner");
  const KEYS = { space: " ", return: "Enter", enter: "Enter" }; // PsychoPy key names -> jsPsych's
  let config = null;
  let params = {}; // the link's query parameters
  let jsPsych = null;

  const esc = (text) =>
    String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
  const para = (text) => esc(text).replace(/\n/g, "<br>");
  const newId = () => Array.from(crypto.getRandomValues(new Uint8Array(16)), (b) => b.toString(16).padStart(2, "0")).join("");
  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
  const lost = () => (config ? config.texts.connection_lost : "The connection to the server is lost; the page keeps trying.");

  class Refusal extends Error {
    constructor(status, body) {
      super(body.error || `refused (${status})`);
      this.status = status;
      this.body = body;
    }
  }

  // attempt() until it succeeds: a failure is tried again (the banner says the connection is lost), a Refusal is
  // the study's answer and ends the tries.
  async function persist(attempt) {
    let wait = 500;
    for (;;) {
      try {
        const value = await attempt();
        banner.hidden = true;
        return value;
      } catch (err) {
        if (err instanceof Refusal) {
          banner.hidden = true;
          throw err;
        }
      }
      banner.textContent = lost();
      banner.hidden = false;
      await sleep(wait);
      wait = Math.min(2 * wait, 5000);
    }
  }

  // One request until the server answers it: a lost connection (also while the body is read), a 5xx, a 408 or a
  // 429 is tried again; another 4xx is the server's refusal.
  const request = (path, options, read) =>
    persist(async () => {
      const response = await fetch(path, { cache: "no-store", credentials: "same-origin", ...options });
      if (response.ok) return read(response);
      if (response.status < 500 && response.status !== 429 && response.status !== 408) {
        throw new Refusal(response.status, await response.json().catch(() => ({})));
      }
      throw new Error(`HTTP ${response.status}`);
    });

  // session serve: the server plans, checks and stores (experiment/web/study.py)
  function serverBackend() {
    const post = (path) => (body) =>
      request(path, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) }, (r) => r.json());
    return {
      start: async () => ({
        config: await request("api/protocol", {}, (r) => r.json()),
        params: Object.fromEntries(new URLSearchParams(window.location.search)),
      }),
      begin: post("api/begin"),
      next: post("api/next"),
      movie: post("api/movie"),
      answer: post("api/answer"),
      done: post("api/done"),
      finish: async () => undefined,
    };
  }
  const backend = (window.morphlabBackend ?? serverBackend)({ persist, request, Refusal, config: () => config });

  // Reports are sent one after the other, in the order given: a retried one never overtakes a later one.
  let queue = Promise.resolve();
  function save(kind, body) {
    const sent = queue.then(() => backend[kind](body));
    queue = sent.catch(() => undefined);
    return sent;
  }

  function fatal(err) {
    const message = err instanceof Refusal ? err.message : lost();
    if (!(err instanceof Refusal)) console.error(err);
    const html = `<div class="ml-text ml-error">${para(message)}</div>`;
    if (jsPsych) jsPsych.abortExperiment(html);
    else display.innerHTML = html;
  }

  const state = {
    participant: null,
    run: newId(),
    ask: null, // the begin answer that asks for the form
    problems: [],
    form: {},
    screens: [], // text screens still to show: {name, text}
    first: null, // this run's first showing (its seq)
    since: 0, // rated showings since the last break
    rest: performance.now(), // the clock of the last break (or the run's start)
    step: null,
    finished: false,
    end: null,
    movie: null, // the current movie's blob: URL
    timing: null,
    rated: false,
    problem: "",
    text: "",
    textRt: null,
    env: {},
  };

  // --- the browser and the window ---------------------------------------------------------------------------
  const canPlay = () => {
    const video = document.createElement("video");
    return config.movie_types.every((type) => video.canPlayType(type) !== "");
  };

  function environment(data) {
    const ratio = window.devicePixelRatio || 1;
    return {
      window_px: [window.innerWidth, window.innerHeight],
      screen_px: [Math.round(window.screen.width * ratio), Math.round(window.screen.height * ratio)],
      device_pixel_ratio: ratio,
      refresh_hz: typeof data.vsync_rate === "number" && isFinite(data.vsync_rate) ? data.vsync_rate : null,
      user_agent: navigator.userAgent,
      browser: data.browser,
      browser_version: data.browser_version,
      os: data.os,
      mobile: data.mobile === true,
      automated: navigator.webdriver === true, // a scripted browser (Playwright, Selenium): a simulated observer
      fullscreen: document.fullscreenElement != null,
    };
  }

  // --- begin or resume ---------------------------------------------------------------------------------------
  function started(answer) {
    if (answer.state === "completed") {
      state.end = answer;
      state.finished = true;
      jsPsych.abortExperiment(endHtml(answer.text, answer.line));
      backend.finish().catch(fatal);
      return;
    }
    if (answer.state === "new") {
      state.ask = answer;
      return;
    }
    state.ask = null;
    state.participant = answer.participant;
    state.screens = answer.opening.slice();
  }

  function begin(extra) {
    return backend.begin({ params, run: state.run, environment: state.env, ...extra }).then(started);
  }

  function formHtml() {
    const parts = [];
    if (state.problems.length) {
      parts.push(`<ul class="ml-problems">${state.problems.map((p) => `<li>${esc(p)}</li>`).join("")}</ul>`);
    }
    if (state.ask.ask_id) {
      parts.push(
        `<label class="ml-field"><span>${esc(config.id_label)} *</span>` +
          `<input type="text" name="participant" required maxlength="200" autocomplete="off">` +
          `<small>${esc(config.id_hint)}</small></label>`,
      );
    }
    config.fields.forEach((f, i) => {
      const required = f.required ? " required" : "";
      let input;
      if (f.kind === "choice") {
        const options = f.choices.map((c, k) => `<option value="${k}">${esc(c)}</option>`).join("");
        input = `<select name="f${i}"${required}><option value="">(choose)</option>${options}</select>`;
      } else if (f.kind === "int") {
        input = `<input type="number" name="f${i}" min="${Number(f.min)}" max="${Number(f.max)}" step="1"${required}>`;
      } else {
        input = `<input type="text" name="f${i}" maxlength="200"${required}>`;
      }
      parts.push(`<label class="ml-field"><span>${esc(f.label)}${f.required ? " *" : ""}</span>${input}</label>`);
    });
    return `<div class="ml-form">${parts.join("")}</div>`;
  }

  function formLoad() {
    const form = document.getElementById("jspsych-survey-html-form");
    for (const [name, value] of Object.entries(state.form)) {
      const input = form.elements.namedItem(name);
      if (input) input.value = value;
    }
  }

  function formSent(done) {
    const answer = state.form;
    const info = {};
    config.fields.forEach((f, i) => {
      const value = answer[`f${i}`] ?? "";
      info[f.name] = f.kind === "choice" && value !== "" ? f.choices[Number(value)] : value;
    });
    const participant = state.ask.ask_id ? answer.participant : state.ask.participant;
    begin({ participant, info }).then(
      () => {
        state.problems = [];
        done();
      },
      (err) => {
        if (err instanceof Refusal && err.status === 400) {
          state.problems = err.body.problems || [err.message];
          done();
        } else fatal(err);
      },
    );
  }

  // --- one step: the next showing --------------------------------------------------------------------------------
  function nextStep(done) {
    const body = {
      participant: state.participant,
      first: state.first,
      since: state.since,
      elapsed_s: (performance.now() - state.rest) / 1000,
    };
    backend.next(body).then((step) => {
      state.step = step;
      if (step.finished) {
        state.finished = true;
        state.end = step;
      } else {
        if (state.first === null) state.first = step.trial.seq;
        state.screens = step.before.slice();
        state.rated = false;
        state.problem = "";
      }
      done();
    }, fatal);
  }

  // The movie fetched whole and decoded to its first frame before its trial starts.
  function preload(done) {
    const trial = state.step.trial;
    if (state.movie) URL.revokeObjectURL(state.movie);
    request(trial.movie, {}, (r) => r.blob())
      .then((blob) => {
        const url = URL.createObjectURL(blob);
        const video = document.createElement("video");
        video.muted = true;
        video.preload = "auto";
        return new Promise((resolve, reject) => {
          video.addEventListener("loadeddata", () => resolve(url), { once: true });
          video.addEventListener("error", () => reject(new Refusal(0, { error: config.texts.browser_refused })), { once: true });
          video.src = url;
        });
      })
      .then((url) => {
        state.movie = url;
        done();
      }, fatal);
  }

  // Frames presented (requestVideoFrameCallback), dropped (getVideoPlaybackQuality), the display's refresh
  // (requestAnimationFrame) and the end of the movie, while it plays.
  function watch(video) {
    const m = { frames: [], raf: [], start: null, end: null, quality: null, stop: new AbortController() };
    video.muted = true;
    video.playsInline = true;
    const frame = (now, meta) => {
      m.frames.push([meta.expectedDisplayTime, meta.presentedFrames]);
      if (m.end === null) video.requestVideoFrameCallback(frame);
    };
    if (video.requestVideoFrameCallback) video.requestVideoFrameCallback(frame);
    const tick = (t) => {
      m.raf.push(t);
      if (m.end === null) requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
    const signal = m.stop.signal;
    video.addEventListener("playing", () => (m.start = m.start ?? performance.now()), { signal });
    video.addEventListener("error", () => fatal(new Refusal(0, { error: config.texts.browser_refused })), { signal });
    // capture on an ancestor: before the plugin's own handler ends the trial
    display.addEventListener(
      "ended",
      () => {
        m.end = performance.now();
        m.quality = video.getVideoPlaybackQuality ? video.getVideoPlaybackQuality() : null;
      },
      { capture: true, signal },
    );
    return m;
  }

  function timing(m) {
    m.stop.abort();
    const end = m.end ?? performance.now();
    const times = m.frames.map((f) => f[0]);
    let intervals;
    let presented;
    if (times.length) {
      intervals = times.slice(1).map((t, k) => (t - times[k]) / 1000);
      intervals.push(Math.max(0, end - times[times.length - 1]) / 1000);
      presented = m.frames[m.frames.length - 1][1] - m.frames[0][1] + 1;
    } else {
      intervals = [Math.max(0, end - (m.start ?? end)) / 1000];
      presented = m.quality ? m.quality.totalVideoFrames - m.quality.droppedVideoFrames : 0;
    }
    const gaps = m.raf
      .slice(1)
      .map((t, k) => t - m.raf[k])
      .sort((a, b) => a - b);
    const refresh = gaps.length ? 1000 / gaps[Math.floor(gaps.length / 2)] : null;
    const first = times.length ? times[0] : m.start ?? end;
    return {
      presented: Math.max(0, presented),
      dropped: m.quality ? m.quality.droppedVideoFrames : 0,
      intervals,
      refresh_hz: refresh && isFinite(refresh) && refresh >= 1 && refresh <= 1000 ? refresh : null,
      window_px: [window.innerWidth, window.innerHeight],
      device_pixel_ratio: window.devicePixelRatio || 1,
      user_agent: navigator.userAgent,
      started: new Date(performance.timeOrigin + first).toISOString(),
    };
  }

  function movieSent(done) {
    const trial = state.step.trial;
    const body = { participant: state.participant, seq: trial.seq, showing: newId(), ...state.timing };
    save("movie", body).then(() => done(), fatal);
  }

  // --- the rating page ---------------------------------------------------------------------------------------
  function ratingHtml() {
    const trial = state.step.trial;
    const block = config.blocks[trial.block];
    const top =
      `<div class="ml-top"><span class="ml-practice">${trial.practice ? esc(config.texts.practice_label) : ""}</span>` +
      `<span class="ml-progress">${trial.progress ? esc(trial.progress) : ""}</span></div>`;
    const scales = block.scales
      .map((s, i) => {
        let points = "";
        for (let v = 1; v <= config.points; v++) {
          points += `<label class="ml-point"><input type="radio" name="s${i}" value="${v}"${s.required ? " required" : ""}><span>${v}</span></label>`;
        }
        return (
          `<fieldset class="ml-scale"><legend>${esc(s.question)}</legend><div class="ml-points">` +
          `<span class="ml-low">${esc(s.low)}</span><span class="ml-dots">${points}</span>` +
          `<span class="ml-high">${esc(s.high)}</span></div></fieldset>`
        );
      })
      .join("");
    const report = block.free_report;
    const area =
      `<label class="ml-report"><span>${esc(report.prompt)}</span>` +
      `<textarea name="report" rows="4" maxlength="${Number(config.max_text)}"${report.required ? " required" : ""}></textarea></label>`;
    const missing = `<p class="ml-missing"${state.problem ? "" : " hidden"}>${esc(state.problem || config.texts.missing)}</p>`;
    return `<div class="ml-rating">${top}${scales}${area}${missing}</div>`;
  }

  function ratingLoad() {
    const trial = state.step.trial;
    const block = config.blocks[trial.block];
    const form = document.getElementById("jspsych-survey-html-form");
    const missing = form.querySelector(".ml-missing");
    const onset = performance.now();
    block.scales.forEach((s, i) => {
      const value = trial.answers[`${s.scale}/${s.part}`];
      const input = value ? form.querySelector(`input[name="s${i}"][value="${Number(value)}"]`) : null;
      if (input) input.checked = true;
    });
    const area = form.querySelector("textarea");
    area.value = trial.text ?? ""; // the stored report, as text: never markup
    state.textRt = null;
    area.addEventListener("input", () => (state.textRt = (performance.now() - onset) / 1000));
    const answered = () =>
      block.scales.every((s, i) => !s.required || form.querySelector(`input[name="s${i}"]:checked`)) &&
      (!block.free_report.required || area.value.trim() !== "");
    form.addEventListener("change", (event) => {
      const input = event.target;
      if (input.type === "radio") {
        const scale = block.scales[Number(input.name.slice(1))];
        const value = Number(input.value);
        trial.answers[`${scale.scale}/${scale.part}`] = value;
        const body = {
          participant: state.participant,
          seq: trial.seq,
          answer: newId(),
          scale: scale.scale,
          part: scale.part,
          value,
          rt_s: (performance.now() - onset) / 1000,
        };
        save("answer", body).catch(fatal);
      }
      if (answered()) missing.hidden = true; // the warning clears once every required answer is given
    });
    area.addEventListener("input", () => answered() && (missing.hidden = true));
    form.addEventListener("invalid", () => (missing.hidden = false), true);
    // the lab's keys: 1..points answer the current scale (marked), Up and Down move between the scales
    const sets = Array.from(form.querySelectorAll(".ml-scale"));
    let current = Math.max(0, sets.findIndex((f) => !f.querySelector("input:checked")));
    const mark = () => sets.forEach((f, i) => f.classList.toggle("ml-current", i === current));
    mark();
    state.keys = new AbortController();
    document.addEventListener(
      "keydown",
      (event) => {
        if (event.target === area || event.altKey || event.ctrlKey || event.metaKey) return;
        const digit = Number(event.key);
        if (Number.isInteger(digit) && digit >= 1 && digit <= config.points && sets.length) {
          const input = sets[current].querySelector(`input[value="${digit}"]`);
          input.checked = true;
          input.dispatchEvent(new Event("change", { bubbles: true }));
          current = Math.min(current + 1, sets.length - 1);
        } else if (event.key === "ArrowDown" || event.key === "ArrowUp") {
          current = Math.min(Math.max(current + (event.key === "ArrowDown" ? 1 : -1), 0), sets.length - 1);
        } else return;
        event.preventDefault();
        mark();
      },
      { signal: state.keys.signal },
    );
  }

  function ratingSent(done) {
    const trial = state.step.trial;
    const who = { participant: state.participant, seq: trial.seq };
    if (state.text !== (trial.text ?? "")) {
      const body = { ...who, answer: newId(), scale: "free_report", part: "whole", text: state.text, rt_s: state.textRt };
      save("answer", body).catch(fatal);
      trial.text = state.text;
    }
    save("done", who).then(
      () => {
        state.rated = true;
        if (!trial.practice) state.since += 1;
        state.screens = state.step.after.slice();
        done();
      },
      (err) => {
        if (err instanceof Refusal && err.status === 409 && err.body.lacking) {
          state.problem = err.message;
          done();
        } else fatal(err);
      },
    );
  }

  function endHtml(text, line) {
    return `<div class="ml-text">${para(text)}${line ? `<p class="ml-code">${esc(line)}</p>` : ""}</div>`;
  }

  // --- the timeline --------------------------------------------------------------------------------------------
  function timeline() {
    const call = (func) => ({ type: jsPsychCallFunction, async: true, func });
    const key = KEYS[config.texts.advance_key.toLowerCase()] ?? config.texts.advance_key;
    const screen = {
      type: jsPsychHtmlKeyboardResponse,
      stimulus: () => `<div class="ml-text">${para(state.screens[0].text)}</div>`,
      choices: [key],
      on_finish: () => {
        if (state.screens.shift().name === "break") {
          state.since = 0;
          state.rest = performance.now();
        }
      },
    };
    const screens = { timeline: [screen], conditional_function: () => state.screens.length > 0, loop_function: () => state.screens.length > 0 };
    const min = config.min_window;
    const steps = [
      {
        type: jsPsychBrowserCheck,
        features: ["width", "height", "browser", "browser_version", "mobile", "os", "fullscreen", "vsync_rate"],
        minimum_width: min[0],
        minimum_height: min[1],
        window_resize_message:
          `<div class="ml-text"><p>${para(config.texts.window_too_small)}</p><p><span id="browser-check-actual-width"></span>` +
          ` × <span id="browser-check-actual-height"></span> &lt; <span id="browser-check-min-width"></span>` +
          ` × <span id="browser-check-min-height"></span></p></div>`,
        inclusion_function: (data) => data.width >= min[0] && data.height >= min[1] && canPlay(),
        exclusion_message: (data) =>
          `<div class="ml-text ml-error">${para(data.width >= min[0] && data.height >= min[1] ? config.texts.browser_refused : config.texts.window_too_small)}</div>`,
        on_finish: (data) => (state.env = environment(data)),
      },
    ];
    if (config.fullscreen) {
      steps.push({
        type: jsPsychFullscreen,
        fullscreen_mode: true,
        message: `<div class="ml-text">${para(config.texts.fullscreen)}</div>`,
        button_label: config.texts.continue_label,
        on_finish: () => (state.env.fullscreen = document.fullscreenElement != null),
      });
    }
    steps.push(call((done) => begin({}).then(done, fatal)));
    const form = {
      type: jsPsychSurveyHtmlForm,
      html: formHtml,
      button_label: config.texts.continue_label,
      on_load: formLoad,
      on_finish: (data) => (state.form = data.response),
    };
    steps.push({
      timeline: [form, call(formSent)],
      conditional_function: () => state.ask !== null,
      loop_function: () => state.ask !== null,
    });
    steps.push(screens);
    const movie = {
      type: jsPsychVideoButtonResponse,
      stimulus: () => [state.movie],
      choices: [],
      controls: false,
      autoplay: true,
      trial_ends_after_video: true,
      response_allowed_while_playing: false,
      width: () => state.step.trial.width,
      height: () => state.step.trial.height,
      on_load: () => (state.watch = watch(document.getElementById("jspsych-video-button-response-stimulus"))),
      on_finish: () => (state.timing = timing(state.watch)),
    };
    const rating = {
      type: jsPsychSurveyHtmlForm,
      html: ratingHtml,
      button_label: config.texts.continue_label,
      on_load: ratingLoad,
      on_finish: (data) => {
        state.keys.abort();
        state.text = data.response.report ?? "";
      },
    };
    const showing = {
      timeline: [
        screens,
        { timeline: [call(preload), movie, call(movieSent)], conditional_function: () => !state.step.trial.shown },
        { timeline: [rating, call(ratingSent)], loop_function: () => !state.rated },
        screens,
      ],
      conditional_function: () => !state.finished,
    };
    steps.push({ timeline: [call(nextStep), showing], loop_function: () => !state.finished });
    steps.push({
      type: jsPsychHtmlKeyboardResponse,
      stimulus: () => endHtml(state.end.end, state.end.line),
      choices: "NO_KEYS",
      on_load: () =>
        backend.finish().then(() => {
          if (state.end.url) setTimeout(() => window.location.assign(state.end.url), 3000);
        }, fatal),
    });
    return steps;
  }

  async function main() {
    ({ config, params } = await backend.start());
    document.title = config.name;
    document.body.style.background = config.colors.background;
    document.body.style.color = config.colors.foreground;
    document.body.style.fontFamily = `"${config.font.replace(/["\\]/g, "")}", sans-serif`;
    jsPsych = initJsPsych({ display_element: display });
    window.morphlab = { state, config }; // read by scripted participants (tests, demos)
    await jsPsych.run(timeline());
  }

  main().catch(fatal);
})();
