/* morphlab browser session in JATOS (session export-web): the backend of session.js without a morphlab server.

   The study plan (study.json, written by experiment/web/jatos.py) holds the page's settings, the screens' texts,
   the movies and the trial lists the lab session plans; this script picks the participant's list, gives the
   page each step as the server's API would (the same replies), and appends every report to the component's
   result data with jatos.appendResultData (one JSON record a line: begin, movie, answer, done, end) before the
   next page shows. `morphlab session import-jatos` stores those records as `session serve` stores its requests.

   The participant id comes from the link (the protocol's [web] participant_param; JATOS passes the study link's
   query on as jatos.urlQueryParameters) or the form. Its list: the plan's entry for the id's SHA-256 (the ids the
   study was exported for), or, where the plan holds every list, the lab's rule (the first 8 bytes of the SHA-256,
   big-endian, modulo the number of lists). What was done is kept in the browser (localStorage), so that reopening
   the link resumes where it stopped and a completed participant cannot start again. */
"use strict";

window.morphlabBackend = ({ persist, request, Refusal, config }) => {
  let plan = null;
  let who = null; // the participant id
  let progress = null; // {info, list, completed, trials: {seq: {shown, done, answers, text}}}
  const NO_JATOS = "This page is a JATOS study component: please open it with the study's JATOS link.";
  const INSECURE = "This study page needs a secure connection (https).";

  const storage = (() => {
    try {
      window.localStorage.setItem("morphlab-probe", "1");
      window.localStorage.removeItem("morphlab-probe");
      return window.localStorage;
    } catch (err) {
      return null; // no storage (a private window): no resume
    }
  })();
  const key = (id) => `morphlab:${plan.protocol_sha256}:${plan.set_hash}:${id}`;
  const load = (id) => {
    try {
      return JSON.parse(storage?.getItem(key(id)) ?? "null");
    } catch (err) {
      return null;
    }
  };
  const keep = () => {
    try {
      storage?.setItem(key(who), JSON.stringify(progress));
    } catch (err) {
      console.error(err); // full: the session goes on, a reload starts it again
    }
  };

  // One record appended to the component's result data, tried again until JATOS confirms it.
  const send = (kind, body) => {
    const ids = {
      worker: jatos.workerId,
      study_result: jatos.studyResultId,
      component_result: jatos.componentResultId,
    };
    const record = {
      morphlab: plan.record,
      protocol_sha256: plan.protocol_sha256,
      kind,
      at: new Date().toISOString(),
      jatos: Object.fromEntries(Object.entries(ids).map(([k, v]) => [k, v == null ? null : String(v)])),
      ...body,
    };
    const line = JSON.stringify(record) + "\n";
    return persist(() => jatos.appendResultData(line));
  };

  async function digest(text) {
    if (!window.crypto?.subtle) throw new Refusal(0, { error: INSECURE });
    const bytes = new Uint8Array(await crypto.subtle.digest("SHA-256", new TextEncoder().encode(text)));
    return Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("");
  }

  // The participant's list, or null when the study has none for the id.
  async function listOf(id) {
    const hex = await digest(id);
    if (plan.participants) return plan.participants[hex] ?? null;
    let pattern = null;
    try {
      pattern = new RegExp(`^(?:${plan.id_pattern})$`);
    } catch (err) {
      pattern = null; // a Python-only pattern: import-jatos checks the id
    }
    if (pattern && !pattern.test(id)) return null;
    return Number(BigInt(`0x${hex.slice(0, 16)}`) % BigInt(plan.list_count));
  }

  // The participant form's entries checked as the server checks them (experiment/participant.py).
  function problems(info) {
    const out = [];
    for (const f of config().fields) {
      const value = String(info[f.name] ?? "").trim();
      if (value === "") {
        if (f.required) out.push(`${f.label}: expected a value (${f.label})`);
      } else if (f.kind === "choice" && !f.choices.includes(value)) {
        out.push(`${f.label}: choose one of ${f.choices.join(", ")}`);
      } else if (f.kind === "int" && !(/^\d+$/.test(value) && f.min <= Number(value) && Number(value) <= f.max)) {
        out.push(`${f.label}: expected a whole number ${f.min}..${f.max}, found '${value}'`);
      }
    }
    return out;
  }

  const screen = (name, block) => ({ name, text: name === "intro" ? plan.screens.intro[block] : plan.screens[name] });
  const trials = () => plan.lists[String(progress.list)];
  const stateOf = (seq) => (progress.trials[seq] ??= { shown: false, done: false, answers: {}, text: null });
  const trialOf = (seq) => trials().find((t) => t.seq === seq);
  const breakDue = (since, elapsed) =>
    (plan.breaks.every_trials > 0 && since >= plan.breaks.every_trials) ||
    (plan.breaks.every_minutes > 0 && elapsed >= 60 * plan.breaks.every_minutes);

  function running(resumed) {
    const names = (resumed ? ["resume"] : []).concat(["instructions"]);
    return { state: "running", participant: who, resumed, opening: names.map((n) => screen(n)) };
  }

  return {
    async start() {
      if (typeof window.jatos === "undefined") throw new Refusal(0, { error: NO_JATOS });
      await new Promise((resolve) => jatos.onLoad(resolve));
      plan = await request("study.json", {}, (r) => r.json());
      const link = Object.fromEntries(new URLSearchParams(window.location.search));
      const params = { ...link, ...(jatos.urlQueryParameters ?? {}) };
      return { config: plan.config, params };
    },

    async begin({ params, run, environment, participant, info }) {
      const linked = params[config().participant_param];
      const given = linked ?? participant;
      if (given == null) return { state: "new", ask_id: true, participant: "" };
      const id = String(given).trim();
      const list = await listOf(id);
      if (list === null) {
        const error = `expected a pseudonymous id (never a name) of this study: ${config().id_hint}, found '${id}'`;
        throw new Refusal(400, { error });
      }
      const stored = load(id);
      if (stored?.completed) return { state: "completed", text: plan.already_completed, ...plan.completion };
      if (stored === null && info == null) return { state: "new", ask_id: linked == null, participant: id };
      if (stored === null) {
        const found = problems(info);
        if (found.length) throw new Refusal(400, { error: found.join("; "), problems: found });
        const checked = Object.fromEntries(config().fields.map((f) => [f.name, String(info[f.name] ?? "").trim()]));
        progress = { info: checked, list, completed: false, trials: {} };
      } else {
        progress = stored;
      }
      who = id;
      const order = trials().map((t) => t.stimulus);
      await send("begin", { participant: who, params, run, environment, info: progress.info, list, order });
      keep();
      return running(stored !== null);
    },

    async next({ first, since, elapsed_s }) {
      const all = trials();
      const i = all.findIndex((t) => !stateOf(t.seq).done);
      if (i < 0) {
        if (!progress.completed) {
          await send("end", { participant: who });
          progress.completed = true;
          keep();
        }
        return { finished: true, end: plan.screens.end, ...plan.completion };
      }
      const t = all[i];
      const start = all.findIndex((x) => x.seq === first);
      const names = start < 0 || i <= start ? t.first : breakDue(since, elapsed_s) ? t.due : t.before;
      const st = stateOf(t.seq);
      const movie = plan.movies[t.stimulus];
      return {
        finished: false,
        trial: {
          seq: t.seq,
          trial: t.trial,
          practice: t.practice,
          block: t.block,
          repetition: t.repetition,
          movie: movie.movie,
          type: movie.type,
          fps: movie.fps,
          frames: movie.frames,
          width: movie.width,
          height: movie.height,
          shown: st.shown,
          progress: t.progress,
          answers: { ...st.answers },
          text: st.text,
        },
        before: names.map((n) => screen(n, t.block)),
        after: t.after.map((n) => screen(n, t.block)),
      };
    },

    async movie(body) {
      const t = trialOf(body.seq);
      await send("movie", { ...body, stimulus: t.stimulus, sha256: plan.movies[t.stimulus].sha256 });
      stateOf(body.seq).shown = true;
      keep();
      return { stored: true };
    },

    async answer(body) {
      await send("answer", body);
      const st = stateOf(body.seq);
      if (body.scale === "free_report") st.text = body.text;
      else st.answers[`${body.scale}/${body.part}`] = body.value;
      keep();
      return { stored: true };
    },

    async done({ seq }) {
      const st = stateOf(seq);
      if (st.done) return { stored: false };
      const block = config().blocks[trialOf(seq).block];
      const lacking = block.scales
        .map((s) => (s.required ? `${s.scale}/${s.part}` : null))
        .filter((name) => name !== null && !(name in st.answers));
      if (block.free_report.required && !(st.text ?? "").trim()) lacking.push("free_report");
      if (lacking.length) throw new Refusal(409, { error: config().texts.missing, lacking });
      await send("done", { participant: who, seq });
      st.done = true;
      keep();
      return { stored: true };
    },

    // The study run ends in JATOS (no JATOS end page: the page shows its own, then the completion URL).
    finish: () => persist(() => jatos.endStudyAjax(true, "completed")),
  };
};
