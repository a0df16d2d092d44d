"""`morphlab stimuli ...`: make morphs, validate motions, build stimulus sets."""

from __future__ import annotations

import argparse
import re
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from morphlab.cli import Parser as CommandParser

HELP = argparse.RawDescriptionHelpFormatter
NEGATIVE_VALUE = re.compile(r"^-\.?\d")  # "-0.5,1.5", "-.5": no option of these parsers starts with a digit
# The commands import the numeric modules when they run, so that `morphlab --help` stays fast.


class SignedValues(argparse.ArgumentParser):
    """An argument parser that reads a value starting with "-" and a digit as the value of the option before it:
    argparse itself takes "--weights -0.5,1.5" for an option without its value, since only a plain number such as
    "-0.5" passes for a negative number. No option of these parsers starts with a digit, so such a word is a value:
    it is joined to its option with "=" ("--weights=-0.5,1.5", argparse's own way to give any value) before
    argparse reads the words. Options taking one value are joined, also when abbreviated; words after "--" are
    left alone. Options are known from add_argument (so not those added through argument groups)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.valued: set[str] = set()  # the option strings that take one value
        self.named: set[str] = set()  # every option string
        super().__init__(*args, **kwargs)  # adds --help through add_argument

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        action = super().add_argument(*args, **kwargs)
        self.named.update(action.option_strings)
        if action.nargs is None and action.option_strings:
            self.valued.update(action.option_strings)
        return action

    def _option_named(self, word: str) -> str | None:
        """The option string a word names: itself, or the one long option it abbreviates."""
        if word in self.named:
            return word
        if self.allow_abbrev and word.startswith("--") and "=" not in word:
            found = [o for o in self.named if o.startswith(word)]
            return found[0] if len(found) == 1 else None
        return None

    def parse_known_args(self, args=None, namespace=None):
        words = list(sys.argv[1:] if args is None else args)
        joined, k = [], 0
        while k < len(words):
            word = words[k]
            if word == "--":
                joined += words[k:]
                break
            if self._option_named(word) in self.valued and k + 1 < len(words) and NEGATIVE_VALUE.match(words[k + 1]):
                joined.append(f"{word}={words[k + 1]}")
                k += 2
                continue
            joined.append(word)
            k += 1
        return super().parse_known_args(joined, namespace)


def register(jobs: argparse._SubParsersAction[CommandParser]) -> None:
    from morphlab.cli import Parser as CommandParser  # here: morphlab.cli imports this module

    p = jobs.add_parser(
        "stimuli",
        help="regenerate stimuli: morph, validate, build",
        description="Regenerate stimuli from prototypes: morphs, physical checks, movies.",
        epilog="example: morphlab stimuli morph --help",
        formatter_class=HELP,
    )

    class Parser(SignedValues, CommandParser):  # the command parser's own behaviour (its one-line errors) kept
        pass

    sub = p.add_subparsers(dest="stimuli_cmd", metavar="CMD", required=True, parser_class=Parser)
    _add_morph(sub)
    _add_validate(sub)
    _add_build(sub)
    _add_render(sub)
    _add_preview(sub)


def _add_morph(sub) -> None:
    from morphlab.stimuli.morph import defaults  # constants only: keeps --help fast

    p = sub.add_parser(
        "morph",
        help="write a morph of prototype motions as BVH",
        description="Morph prototype motions with one of the five methods (hstmm-constant, "
        "hstmm-constant-notw, hstmm-continuous, hstmm-continuous-notw, pca) and write "
        "BVH. Give a protocol file ([morph] table, see stimuli/morph_protocol.py) or the "
        "prototypes on the command line; options given on the command line override "
        "the protocol's. One segmentation file is the template for the first "
        "prototype (the others are segmented like it); without one every motion is a "
        "single primitive. Weights default to equal weights. A path written "
        "mocap:<dataset>/<file> is taken from $MORPHLAB_MOCAP_DIR if set and it is there, else from the "
        "folder 'morphlab data fetch' downloads into (see 'morphlab data list').",
        epilog="example: morphlab stimuli morph protocols/morph_kata.toml --out kata.bvh\n"
        "example: morphlab stimuli morph --prototype a.bvh --prototype b.bvh "
        "--method hstmm-constant --weights 0.3,0.7 --out ab.bvh\n"
        "example: morphlab stimuli morph --prototype mocap:hachaj_kata_pairs/pinian_nidan.bvh "
        "--prototype mocap:hachaj_kata_pairs/2-pinian_nidan.bvh "
        "--segmentation protocols/segmentation/pinan_nidan_marcin.toml --ramp 1,0:0,1 "
        "--out kata.bvh",
        formatter_class=HELP,
    )
    p.add_argument("protocol", nargs="?", help="morph protocol (.toml)")
    p.add_argument(
        "--prototype",
        action="append",
        default=[],
        metavar="FILE",
        help="prototype motion, .bvh or .amc (repeat; mocap:<path> allowed)",
    )
    p.add_argument(
        "--segmentation",
        action="append",
        default=[],
        metavar="TOML",
        help="segmentation file: one (template for the first prototype) or one per prototype",
    )
    p.add_argument("--method", help=f"morph method (default {defaults.DEFAULT_METHOD})")
    p.add_argument("--weights", metavar="W,W,..", help="constant weights, one per prototype, summing to 1")
    p.add_argument("--ramp", metavar="START:END", help="linear ramp over the sequence, e.g. 1,0:0,1")
    p.add_argument(
        "--extrapolate",
        action="store_true",
        help="with --weights or --ramp: allow weights outside [0, 1] (still summing to 1)",
    )
    p.add_argument("--steps", type=int, help=f"correspondence samples per primitive (default {defaults.DEFAULT_STEPS})")
    p.add_argument("--fps", type=float, help="output frame rate, Hz (default: the first prototype's)")
    p.add_argument(
        "--lambda",
        dest="lam",
        type=float,
        help="time-shift penalty of the correspondence, [x]² per primitive duration² "
        f"(default {defaults.DEFAULT_LAMBDA:g})",
    )
    p.add_argument("--reference", help="correspondence reference: average (default) or a prototype index")
    p.add_argument("--pca-components", type=int, help="PCA components (default: 99%% of the variance)")
    p.add_argument("--out", help="output BVH file (not one of the inputs; written atomically)")
    p.set_defaults(run=_morph)


def _morph(args) -> int:
    """Build the morph job from a protocol and/or options, run it, write BVH; exit code 2 on bad input."""
    from dataclasses import replace

    from morphlab.errors import ArgumentError, InputError
    from morphlab.output import check_output_file
    from morphlab.schema.morph import memory_note, prototype_index
    from morphlab.stimuli.morph.defaults import METHOD_NAMES
    from morphlab.stimuli.morph.protocol import (
        NUMBERS,
        MorphJob,
        extrapolate_hint,
        parse_weights,
        read_morph_protocol,
        resolve_path,
        run_job,
    )
    from morphlab.stimuli.morph.schedule import constant, ramp

    if args.protocol:
        job = read_morph_protocol(args.protocol)
    elif args.prototype:
        job = MorphJob(tuple(resolve_path(f) for f in args.prototype))
    else:
        raise InputError("command line", None, "expected a protocol file or --prototype files")
    if args.prototype and args.protocol:
        job = replace(job, prototypes=tuple(resolve_path(f) for f in args.prototype))
    if args.segmentation:
        job = replace(job, segmentations=tuple(resolve_path(f) for f in args.segmentation))
    if args.method is not None:
        if args.method not in METHOD_NAMES:
            raise InputError("--method", None, f"expected one of {', '.join(METHOD_NAMES)}, found {args.method!r}")
        job = replace(job, method=args.method)
    if args.weights is not None and args.ramp is not None:
        raise InputError("command line", None, "expected --weights or --ramp, not both")
    try:
        if args.weights is not None:
            job = replace(job, schedule=constant(parse_weights(args.weights), args.extrapolate))
        if args.ramp is not None:
            start, sep, end = args.ramp.partition(":")
            if not sep:
                raise InputError("--ramp", None, f"expected START:END such as 1,0:0,1, found {args.ramp!r}")
            job = replace(
                job, schedule=ramp(parse_weights(start, "--ramp"), parse_weights(end, "--ramp"), args.extrapolate)
            )
    except ArgumentError as exc:  # the engine's check of the weights, said with the option
        option = "--weights" if args.weights is not None else "--ramp"
        raise InputError(option, None, extrapolate_hint(exc.detail, command_line=True)) from None
    for key, attr, what, ok in NUMBERS:
        value = getattr(args, attr)
        if value is not None:
            if not ok(value):
                option = f"--{key.replace('_', '-')}"
                raise InputError(option, None, f"expected {what}, found {value!r}{memory_note(key, value)}")
            job = replace(job, **{attr: value})
    if args.reference is not None:
        ref = int(args.reference) if args.reference.isascii() and args.reference.isdecimal() else args.reference
        expected = prototype_index(ref, len(job.prototypes), average=True)
        if expected:
            raise InputError("--reference", None, f"expected {expected}, found {args.reference!r}")
        job = replace(job, reference=ref)
    if args.out is not None:
        inputs = (*job.prototypes, *job.segmentations, *([args.protocol] if args.protocol else []))
        job = replace(job, out=check_output_file(args.out, "--out", inputs, (".bvh",)))
    if job.out is None:
        raise InputError(args.protocol or "command line", "out", "expected an output file (--out)")
    motion = run_job(job)
    print(f"wrote {job.out}: {motion.name}, {motion.n_frames} frames at {motion.fps:g} Hz ({motion.duration:.2f} s)")
    return 0


def _add_validate(sub) -> None:
    p = sub.add_parser(
        "validate",
        help="physical and artifact checks of motions (ZMP, foot sliding, ...)",
        description="Physical and artifact validation of motion files (BVH, ASF/AMC, C3D): ZMP "
        "distance from the support polygon, foot contacts and sliding, self-collision, "
        "joint limits, bone lengths, ground penetration, jerk, posture distance. "
        "Prints a table per motion (each metric with its unit, threshold and meaning) and "
        "writes validation.csv (one row per motion: stimulus + numeric metrics), "
        "validation.json (the same with units, thresholds, details and notes) and "
        "zmp_distance.png (the paper's Fig. 5) into --out. Skeletons of any naming "
        "convention (Mixamo, CMU, Biped, Rigify, ...) get the de Leva mass model from "
        "their joint names and hierarchy.",
        epilog="example: morphlab stimuli validate walk.bvh --out checks/\n"
        "example: morphlab stimuli validate morph.bvh --prototype a.bvh --prototype b.bvh "
        "--out checks/",
        formatter_class=HELP,
    )
    p.add_argument("motions", nargs="+", metavar="MOTION", help="motion files (.bvh, .amc, .c3d; mocap:<path> allowed)")
    p.add_argument(
        "--out",
        required=True,
        help="output folder: new, empty, or written by an earlier validate run (whose files it replaces)",
    )
    p.add_argument("--force", action="store_true", help="replace whatever the output folder holds")
    p.add_argument(
        "--prototype",
        action="append",
        default=[],
        metavar="FILE",
        help="prototype motion for the posture distance (repeat for several; mocap:<path> allowed)",
    )
    p.add_argument("--height", type=float, default=1.75, help="body height of the mass model, m (default 1.75)")
    p.add_argument("--mass", type=float, default=79.0, help="body mass of the mass model, kg (default 79)")
    p.add_argument("--sex", choices=("male", "female"), default="male", help="de Leva table (default male)")
    p.add_argument(
        "--cutoff",
        type=float,
        default=6.0,
        help="cut-off of the smoothing differentiator for the ZMP (CoM accelerations, segment "
        "rotations), Hz (default 6)",
    )
    p.set_defaults(run=_validate)


def _validate(args) -> int:
    """Load, check and report each motion; exit code 2 on bad input (message on stderr)."""
    from dataclasses import replace
    from pathlib import Path

    from morphlab.errors import ArgumentError, InputError
    from morphlab.output import RunFolder
    from morphlab.resources import resolve_input
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.physics.validate import validate
    from morphlab.stimuli.physics.validate_io import format_table, write_results

    options = {"height": "--height", "mass": "--mass", "sex": "--sex", "cutoff_hz": "--cutoff"}
    motions = [resolve_input(f) for f in args.motions]
    prototypes = [resolve_input(f) for f in args.prototype]
    # claimed before the work; nothing of an earlier run is removed until the results are written
    with RunFolder(args.out, "validate", args.force, inputs=motions + prototypes) as run:
        try:
            protos = [load_motion(f) for f in prototypes]
            results, names = [], set()
            for path in motions:
                motion = load_motion(path)
                name = motion.name or Path(path).stem
                if name in names:  # one row per stimulus: disambiguate equal file names by their folder
                    name = f"{Path(path).parent.name}/{name}"
                names.add(name)
                results.append(
                    validate(
                        replace(motion, name=name),
                        protos,
                        height=args.height,
                        mass=args.mass,
                        sex=args.sex,
                        cutoff_hz=args.cutoff,
                    )
                )
        except ArgumentError as exc:  # validate()'s own arguments are this command's options
            if exc.source == "validate" and exc.where in options:
                raise InputError(options[exc.where], None, exc.detail) from None
            raise
        for r in results:
            print("\n" + format_table(r))
        paths = write_results(results, run)
    print(f"\nwrote {', '.join(str(p) for p in paths)}")
    return 0


def _add_build(sub) -> None:
    p = sub.add_parser(
        "build",
        help="render a stimulus set (H.264 movies + manifest) from a protocol",
        description="Morph, validate and render every stimulus of a stimulus-set protocol (a [morph] table plus "
        "[stimuli] and [render], see stimuli/render/protocol.py) into --out, with manifest.json (ids, methods, "
        "schedules, sources with SHA-256, rendering parameters, frames, durations, validation metrics, "
        "software versions, content hashes). A rebuild skips stimuli whose inputs are unchanged. Rendering: "
        "pyrender offscreen, --platform egl (default; Mesa or GPU EGL) or osmesa (libosmesa6).",
        epilog="example: morphlab stimuli build protocols/stimuli_kata.toml --out sets/kata --jobs 2\n"
        "example: morphlab stimuli build protocols/stimuli_locomotion.toml --out sets/locomotion --scheduler tcp://host:8786",
        formatter_class=HELP,
    )
    p.add_argument("protocol", help="stimulus-set protocol (.toml)")
    p.add_argument("--out", required=True, help="set folder (new, empty, or an earlier build of a set)")
    p.add_argument("--force", action="store_true", help="rebuild every stimulus; replace whatever the folder holds")
    p.add_argument("--jobs", type=int, default=1, help="parallel processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the stimuli on a dask.distributed scheduler")
    p.add_argument("--platform", choices=("egl", "osmesa"), help="OpenGL platform (default: the protocol's, egl)")
    p.add_argument("--size", metavar="WxH", help="override the movie size, e.g. 320x240 (even numbers)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--sheet", action="store_true", help="also write <out>/contact_sheet.png")
    p.set_defaults(run=_build)


def _overrides(args) -> dict:
    from morphlab.errors import InputError

    out = {}
    if getattr(args, "platform", None):
        out["platform"] = args.platform
    if getattr(args, "size", None):
        w, sep, h = args.size.lower().partition("x")
        # isdecimal, not isdigit: "²" is a digit that int() refuses; the length bounds int()'s work
        if not (sep and all(v.isascii() and v.isdecimal() and len(v) <= 5 for v in (w, h))):
            raise InputError("--size", None, f"expected WIDTHxHEIGHT such as 640x480, found {args.size!r}")
        out |= {"width": int(w), "height": int(h)}  # their range is the settings' (render.width, render.height)
    return out


def _build(args) -> int:
    """Build the set; exit code 2 on bad input (one line on stderr)."""
    from morphlab.stimuli.render.build import build_set
    from morphlab.stimuli.render.preview import contact_sheet

    manifest = build_set(
        args.protocol,
        args.out,
        force=args.force,
        jobs=args.jobs,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        overrides=_overrides(args),
    )
    sheet = contact_sheet(args.out) if args.sheet else None
    print(f"wrote {len(manifest['stimuli'])} stimuli and manifest.json to {args.out}" + (f"; {sheet}" if sheet else ""))
    return 0


def _add_render(sub) -> None:
    p = sub.add_parser(
        "render",
        help="render one motion file as a movie (quick look)",
        description="Render a motion (.bvh, .amc, .c3d) as an H.264 mp4, or as PNG frames when --out has no "
        ".mp4 suffix. The avatar is built on the de Leva body model of the skeleton; the points style shows a "
        "point-light display (C3D markers only as points). --settings takes the [render] table of a protocol.",
        epilog="example: morphlab stimuli render mocap:bandai_namco/dataset-1_walk_old_001.bvh --out old.mp4\n"
        "example: morphlab stimuli render mocap:c3d_org_samples/gait-raw.c3d --style points --out gait.mp4",
        formatter_class=HELP,
    )
    p.add_argument("motion", help="motion file (mocap:<path> allowed)")
    p.add_argument(
        "--out",
        required=True,
        help="output .mp4 file, or a folder for PNG frames (new, empty, or an earlier render's, whose frames it "
        "replaces)",
    )
    p.add_argument("--force", action="store_true", help="replace whatever the PNG folder holds")
    p.add_argument("--style", choices=("avatar", "points"), help="avatar (default) or points")
    p.add_argument("--settings", metavar="TOML", help="a protocol whose [render] table to use")
    p.add_argument("--fps", type=float, help="movie frame rate (default 60)")
    p.add_argument("--size", metavar="WxH", help="movie size, e.g. 640x480 (even numbers)")
    p.add_argument("--platform", choices=("egl", "osmesa"), help="OpenGL platform (default egl)")
    p.set_defaults(run=_render)


def _render(args) -> int:
    """Render one motion; exit code 2 on bad input. The output is checked before the motion is loaded."""
    from pathlib import Path

    from morphlab.extras import require

    require("render", "rendering a movie")
    from morphlab.errors import InputError, load_toml
    from morphlab.output import RunFolder, check_output_file
    from morphlab.resources import resolve_input
    from morphlab.stimuli.io.load import load_motion
    from morphlab.stimuli.render.movie import render_movie
    from morphlab.stimuli.render.settings import read_render_settings

    table = load_toml(args.settings).get("render", {}) if args.settings else {}
    if not isinstance(table, dict):
        raise InputError(args.settings, "render", f"expected a table, found {table!r}")
    table = {**table, **_overrides(args)}
    if args.style:
        table["style"] = args.style
    if args.fps is not None:
        table["fps"] = args.fps
    out = Path(args.out)
    table["format"] = "mp4" if out.suffix.lower() == ".mp4" else "png"
    settings = read_render_settings(table, args.settings or "command line")
    source = resolve_input(args.motion)
    inputs = [source, *([args.settings] if args.settings else [])]
    if table["format"] == "mp4":
        check_output_file(out, "--out", inputs=inputs, suffixes=(".mp4",))
        info = render_movie(load_motion(source), settings, out)
    else:
        with RunFolder(args.out, "stimuli-render", args.force, inputs=inputs) as run:
            info = render_movie(load_motion(source), settings, run)
    print(
        f"wrote {out}: {info.frames} frames at {info.fps:g} fps ({info.duration_s:.2f} s), {info.width}x{info.height}"
    )
    return 0


def _add_preview(sub) -> None:
    p = sub.add_parser(
        "preview",
        help="contact sheet of a built stimulus set",
        description="Write a contact sheet PNG: a few labelled frames of every stimulus of a built set. The set "
        "is checked first: every movie inside the set folder and as its manifest.json describes it.",
        epilog="example: morphlab stimuli preview sets/kata",
        formatter_class=HELP,
    )
    p.add_argument("folder", help="a built stimulus set (with manifest.json)")
    p.add_argument("--out", help="the PNG (default <folder>/contact_sheet.png; not the manifest or a movie)")
    p.add_argument("--frames", type=int, default=5, help="frames per stimulus, 1 .. 50 (default 5)")
    p.set_defaults(run=_preview)


def _preview(args) -> int:
    from morphlab.errors import ArgumentError, InputError
    from morphlab.stimuli.render.preview import contact_sheet

    try:
        path = contact_sheet(args.folder, args.out, args.frames)
    except ArgumentError as exc:  # contact_sheet's per_stimulus is this command's --frames
        if exc.where != "per_stimulus":
            raise
        raise InputError("--frames", None, exc.detail) from None
    print(f"wrote {path}")
    return 0
