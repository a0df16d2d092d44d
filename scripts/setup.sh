#!/usr/bin/env bash
# Set up morphlab on Debian 12: system packages (apt, only those missing), a venv in .venv, the project
# with everything the main job and the tests use. Run as root or as a user with sudo.
set -euo pipefail
cd "$(dirname "$0")/.."

# Xvfb for PsychoPy windows, Mesa EGL for pyrender offscreen rendering, audio libs PsychoPy loads,
# chromium for the HTML report's browser test and the browser session's, python3-venv for the venv, Qt's xcb libraries
# for PsychoPy's participant dialog (PyQt6), nodejs and npm for the browser session's jsPsych.
packages=(python3 python3-venv xvfb xauth xdotool libgl1 libgl1-mesa-dri libglx-mesa0 libegl1 libegl-mesa0
          libglu1-mesa libosmesa6 libportaudio2 libsndfile1 libusb-1.0-0 libjack-jackd2-0 chromium
          libxcb-icccm4 libxcb-keysyms1 libxcb-cursor0 libxcb-image0 libxcb-render-util0 libxkbcommon-x11-0)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Debian's nodejs and npm only where no npm is found (a node.js of another source brings its own npm)
command -v npm >/dev/null 2>&1 || missing+=(nodejs npm)
if [ ${#missing[@]} -gt 0 ]; then
  sudo=""; [ "$(id -u)" -eq 0 ] || sudo="sudo"
  echo "installing system packages: ${missing[*]}"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -c constraints.txt -e '.[test]'
# byte-compile the project's own modules, as pip does for installed packages: where PYTHONDONTWRITEBYTECODE is set,
# each process (every worker of a stimulus build) would otherwise compile them again, 0.13 s of a worker's start
.venv/bin/python -m compileall -q morphlab stimuli experiment analysis >/dev/null
# jsPsych 8 and the plugins of the browser session (morphlab session serve), at the versions
# experiment/web/package.json pins, from the npm registry into .web/ (git-ignored; the app serves it from there)
mkdir -p .web
cp experiment/web/package.json .web/package.json
npm install --prefix .web --no-audit --no-fund --loglevel=error >/dev/null
echo "morphlab is set up in $(pwd)/.venv (jsPsych for the browser session in $(pwd)/.web)"
