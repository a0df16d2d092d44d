"""The browser session: the lab's rating session as a web page (jsPsych 8) served by the lab's own server
(`app.create_app`, ``morphlab session serve``), with the same protocol, stimulus sets, trial plan and database."""
