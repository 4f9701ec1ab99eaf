"""Render a test episode of a trained policy offscreen: an animated GIF and a filmstrip PNG.

``python -m kspin.deep.render RUN_DIR --seed N --out gait.gif [--strip strip.png]
[--episode J] [--frames 8]`` replays test episode ``J`` of seed ``N`` (``reset(seed=
derive_seed(N, 4, J))``, the run's deterministic policy: the same episode as eval.json's
``returns[J]``), labels it with :func:`kspin.deep.gaits.classify`, and writes

- a GIF at about real time (one frame every ``stride`` steps, ``stride = round(1 / (fps *
  dt))``, at most ``--max-gif-frames`` frames), and
- a filmstrip: ``--frames`` evenly spaced frames side by side in one PNG, each with its
  time in seconds written on it, under a header with the task, seed, episode, return and
  gait label, for a person to check the label by eye.

The episode is first recorded without rendering (:func:`kspin.deep.gaits.record_trace`),
then each wanted state is restored (``set_state(qpos, qvel)``) in a second env made with
``render_mode="rgb_array"`` and drawn with Gymnasium's default camera settings of the task
(distance, elevation), pointed at the torso (body 1) in every frame: some tasks' default
camera is a free camera that stays where the episode started. Rendering is offscreen OpenGL on the CPU: ``MUJOCO_GL=egl`` (set here
unless the caller set it; needs an EGL library, e.g. Debian's ``libegl1`` + ``libegl-mesa0``)
or ``MUJOCO_GL=osmesa`` (``libosmesa6``), with Mesa's software renderer on a CPU core
(docs/gaits.md gives its speed). GIFs are written with imageio if installed
(Gymnasium's MuJoCo extra installs it), else Pillow.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything creates a MuJoCo GL context

import argparse  # noqa: E402
import sys  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from kspin.deep.envs import STREAM_EVAL, check_env_id, derive_seed  # noqa: E402
from kspin.deep.gaits import GaitLabel, Trace, classify, record_trace, task_of  # noqa: E402
from kspin.deep.policy import load_policy  # noqa: E402
from kspin.deep.registry import read_config  # noqa: E402
from kspin.validation import invalid  # noqa: E402


class RenderUnavailable(RuntimeError):
    """No offscreen OpenGL context could be made (no EGL / OSMesa library)."""


def make_render_env(env_id: str, env_kwargs: dict[str, Any] | None = None, width: int = 320,
                    height: int = 240) -> gym.Env:
    """``gymnasium.make(env_id, render_mode="rgb_array", width, height, **env_kwargs)``,
    unwrapped."""
    return gym.make(check_env_id(env_id), render_mode="rgb_array", width=width, height=height,
                    disable_env_checker=True, **(env_kwargs or {})).unwrapped


def render_states(trace: Trace, steps: Sequence[int], width: int = 320, height: int = 240,
                  env_kwargs: dict[str, Any] | None = None) -> list[np.ndarray]:
    """Frames of the recorded states ``steps`` (indices into ``trace.qpos``, 0..T).

    Returns:
        ``[H, W, 3]`` uint8 RGB frames, one per entry of ``steps``.
    """
    env = make_render_env(trace.env_id, env_kwargs, width, height)
    try:
        env.reset(seed=trace.reset_seed)
        frames: dict[int, np.ndarray] = {}
        out = []
        for t in steps:
            t = int(t)
            if t not in frames:
                env.set_state(trace.qpos[t], trace.qvel[t])
                try:
                    _follow_torso(env)
                    frame = env.render()
                except Exception as exc:  # the GL backends raise assorted errors
                    raise RenderUnavailable(
                        f"offscreen rendering failed with MUJOCO_GL="
                        f"{os.environ.get('MUJOCO_GL')!r} ({type(exc).__name__}: {exc}); "
                        "install an EGL library (Debian: libegl1 libegl-mesa0) or OSMesa "
                        "(libosmesa6, then MUJOCO_GL=osmesa)") from exc
                frames[t] = np.asarray(frame, dtype=np.uint8).copy()
            out.append(frames[t])
        return out
    finally:
        env.close()


def _follow_torso(env: gym.Env) -> None:
    """Point the render camera at body 1 (the torso or root of every MuJoCo locomotion task)
    in the current state: Gymnasium renders these tasks with a free camera (it resets the
    camera type at every frame), which for some (HalfCheetah-v5) stays where the episode
    started. Keeps the task's distance and elevation."""
    renderer = getattr(env, "mujoco_renderer", None)
    get_viewer = getattr(renderer, "_get_viewer", None)
    cam = getattr(get_viewer("rgb_array"), "cam", None) if get_viewer else None
    if cam is not None:
        cam.lookat[:] = env.unwrapped.data.xpos[1]


def gif_steps(trace: Trace, fps: float = 20.0, max_frames: int = 300) -> tuple[list[int], float]:
    """The states a GIF shows and its frame duration (s): every ``stride``-th state, ``stride
    = max(1, round(1 / (fps * dt)))``, made larger until at most ``max_frames`` remain; the
    last state is always shown."""
    stride = max(1, round(1.0 / (fps * trace.dt)))

    def frames(k: int) -> int:  # every k-th state from 0, and the last one
        return trace.steps // k + 1 + (trace.steps % k != 0)

    while frames(stride) > max_frames and stride < max(1, trace.steps):
        stride += 1
    steps = list(range(0, trace.steps + 1, stride))
    if steps[-1] != trace.steps:
        steps.append(trace.steps)
    return steps, stride * trace.dt


def strip_steps(trace: Trace, n: int) -> list[int]:
    """``n`` evenly spaced states from the first (0) to the last (T)."""
    return [int(round(x)) for x in np.linspace(0, trace.steps, max(1, n))]


def write_gif(frames: Sequence[np.ndarray], path: str | Path, frame_s: float) -> None:
    """An endlessly looping GIF of ``frames`` (``[H, W, 3]`` uint8), ``frame_s`` s each
    (at least 0.02 s: viewers slow down shorter GIF frames)."""
    ms = max(20, int(round(frame_s * 1000)))
    try:
        import imageio.v2 as imageio
    except ImportError:
        imageio = None
    if imageio is not None:
        imageio.mimsave(str(path), list(frames), format="GIF", duration=ms, loop=0)
        return
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=ms, loop=0)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed-size bitmap font
        return ImageFont.load_default()


def filmstrip(frames: Sequence[np.ndarray], times: Sequence[float],
              title: str | Sequence[str] = "", *, columns: int | None = None,
              stamps: Sequence[str] | None = None) -> Any:
    """One image: ``frames`` in rows of ``columns`` (default: one row), each stamped with its
    time (or ``stamps``), a header above.

    Args:
        frames: ``[H, W, 3]`` uint8 frames of equal size.
        times: the time of each frame (s).
        title: header line(s).
        columns: frames per row (``None``: all in one row).
        stamps: the text on each frame (default ``t = ... s``).

    Returns:
        A ``PIL.Image.Image`` (RGB).
    """
    from PIL import Image, ImageDraw

    h, w = frames[0].shape[:2]
    if stamps is None:
        stamps = [f"t = {t:.2f} s" for t in times]
    if len(times) != len(frames):
        raise invalid("times", len(times), f"one time per frame ({len(frames)})")
    if len(stamps) != len(frames):
        raise invalid("stamps", len(stamps), f"one stamp per frame ({len(frames)})")
    if columns is not None and (not isinstance(columns, int) or columns < 1):
        raise invalid("columns", columns, "a positive int or None")
    cols = len(frames) if columns is None else min(columns, len(frames))
    n_rows = -(-len(frames) // cols)
    lines = [title] if isinstance(title, str) else list(title)
    lines = [s for s in lines if s]
    fs = max(10, h // 14)
    hs = max(11, min(18, (w * cols) // 90))
    header = (hs + 4) * len(lines) + (4 if lines else 0)
    pad = 2
    img = Image.new("RGB", (cols * (w + pad) + pad, header + n_rows * (h + pad) + pad),
                    "white")
    draw = ImageDraw.Draw(img)
    font, hfont = _font(fs), _font(hs)
    for i, line in enumerate(lines):
        draw.text((pad + 2, 2 + i * (hs + 4)), line, fill="black", font=hfont)
    for i, (f, label) in enumerate(zip(frames, stamps, strict=True)):
        x = pad + (i % cols) * (w + pad)
        y = header + pad + (i // cols) * (h + pad)
        img.paste(Image.fromarray(np.asarray(f, dtype=np.uint8)), (x, y))
        box = draw.textbbox((0, 0), label, font=font)
        draw.rectangle((x, y, x + box[2] - box[0] + 6, y + box[3] - box[1] + 6), fill="white")
        draw.text((x + 3 - box[0], y + 3 - box[1]), label, fill="black", font=font)
    return img


def burst_steps(trace: Trace, n: int, span_s: float = 1.0) -> list[int]:
    """``n`` evenly spaced states over about ``span_s`` seconds in the middle of the episode
    (consecutive motion: a hop's flight, a stride), clipped to the episode."""
    span = min(trace.steps, max(1, int(round(span_s / trace.dt))))
    start = max(0, trace.steps // 2 - span // 2)
    return [int(round(x)) for x in np.linspace(start, start + span, max(1, n))]


def _stack(images: Sequence[Any]) -> Any:
    from PIL import Image

    out = Image.new("RGB", (max(i.width for i in images), sum(i.height for i in images)),
                    "white")
    y = 0
    for i in images:
        out.paste(i, (0, y))
        y += i.height
    return out


def strip_header(trace: Trace, label: GaitLabel, title: str = "",
                 blind: bool = False) -> list[str]:
    """The filmstrip's header lines: ``title`` (default the env id), the episode's length and
    how it ended, and unless ``blind`` its return, gait label, margin and deciding
    condition."""
    end = "terminated" if trace.terminated[-1] else "time limit"
    info = f"{trace.steps} steps ({trace.duration:.2f} s, {end})"
    if blind:
        return [title or trace.env_id, info]
    return [title or trace.env_id,
            f"{info}, return {trace.episode_return:.1f}; gait: {label.label} "
            f"(margin {label.margin:+.2f})", label.rule]


def strip_image(trace: Trace, label: GaitLabel, *, title: str = "", frames: int = 8,
                burst: int = 0, columns: int | None = None, blind: bool = False,
                width: int = 320, height: int = 240,
                env_kwargs: dict[str, Any] | None = None) -> Any:
    """The filmstrip of a recorded episode (``PIL.Image``): ``frames`` evenly spaced states
    from the first to the last, then (``burst > 0``) ``burst`` states over one second from
    the middle; each frame stamped with its time and the root's x position (m; +x is the
    direction the reward pays for), so that motion shows on still frames.

    The header names the task, the episode's length and how it ended, and unless ``blind``
    its return and gait label with margin and deciding condition. ``blind`` is for labelling
    by eye without seeing the rules' answer.
    """
    lines = strip_header(trace, label, title, blind)
    blocks = [("", strip_steps(trace, frames))]
    if burst > 0:
        blocks.append((f"{burst} frames over about 1 s from the middle of the episode",
                       burst_steps(trace, burst)))
    images = []
    for i, (sub, steps) in enumerate(blocks):
        frames_ = render_states(trace, steps, width, height, env_kwargs)
        stamps = [f"t = {t * trace.dt:.2f} s, x = {trace.qpos[t, 0]:+.1f} m" for t in steps]
        images.append(filmstrip(frames_, [t * trace.dt for t in steps],
                                lines if i == 0 else sub, columns=columns, stamps=stamps))
    return _stack(images)


def render_rollout(
    env_id: str,
    act: Callable[[np.ndarray], np.ndarray],
    reset_seed: int | None,
    gif: str | Path | None = None,
    strip: str | Path | None = None,
    *,
    env_kwargs: dict[str, Any] | None = None,
    max_steps: int | None = None,
    frames: int = 8,
    width: int = 320,
    height: int = 240,
    fps: float = 20.0,
    max_gif_frames: int = 300,
    title: str = "",
    burst: int = 0,
    columns: int | None = None,
    blind: bool = False,
) -> tuple[Trace, GaitLabel]:
    """Record one episode of ``act``, label it, and write its GIF and/or filmstrip.

    Args:
        env_id: as :func:`kspin.deep.gaits.record_trace`.
        act: as :func:`kspin.deep.gaits.record_trace`.
        reset_seed: as :func:`kspin.deep.gaits.record_trace`.
        env_kwargs: as :func:`kspin.deep.gaits.record_trace`.
        max_steps: as :func:`kspin.deep.gaits.record_trace`.
        gif: GIF path (``None``: none).
        strip: filmstrip PNG path (``None``: none).
        frames: filmstrip frames.
        width: frame width (pixels).
        height: frame height (pixels).
        fps: GIF playback frames per second (about real time).
        max_gif_frames: at most this many GIF frames (the stride grows).
        title: first header line of the filmstrip.
        burst: filmstrip frames over one second from the middle of the episode (0: none).
        columns: filmstrip frames per row (``None``: one row per block).
        blind: filmstrip header without the return and the gait label (:func:`strip_image`).

    Returns:
        ``(trace, label)``.
    """
    task_of(env_id)
    for name, v in (("frames", frames), ("width", width), ("height", height),
                    ("max_gif_frames", max_gif_frames)):
        if not isinstance(v, int) or v < 1:
            raise invalid(name, v, "a positive int")
    if not isinstance(burst, int) or burst < 0:
        raise invalid("burst", burst, "an int >= 0")
    if columns is not None and (not isinstance(columns, int) or columns < 1):
        raise invalid("columns", columns, "a positive int or None")
    if not fps > 0:
        raise invalid("fps", fps, "a positive number")
    trace = record_trace(env_id, act, reset_seed, env_kwargs, max_steps)
    label = classify(env_id, trace)
    if gif is not None:
        steps, frame_s = gif_steps(trace, fps, max_gif_frames)
        write_gif(render_states(trace, steps, width, height, env_kwargs), gif, frame_s)
    if strip is not None:
        strip_image(trace, label, title=title, frames=frames, burst=burst, columns=columns,
                    blind=blind, width=width, height=height, env_kwargs=env_kwargs
                    ).save(strip)
    return trace, label


def render_run(run_dir: str | Path, seed: int, gif: str | Path | None,
               strip: str | Path | None = None, episode: int = 0,
               **kwargs: Any) -> tuple[Trace, GaitLabel]:
    """:func:`render_rollout` of test episode ``episode`` of seed ``seed`` of a finished run
    (its saved policy, :func:`kspin.deep.load_policy`; reset ``derive_seed(seed, 4,
    episode)``; the run's env kwargs and time limit)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise invalid("run_dir", str(run_dir), "an existing kspin.deep run directory")
    cfg = read_config(run_dir)
    task_of(cfg.env_id)
    if not isinstance(episode, int) or episode < 0:
        raise invalid("episode", episode, "an int >= 0")
    max_steps = kwargs.pop("max_steps", None)
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int)
                                  or max_steps < 1):
        raise invalid("max_steps", max_steps, "None (the run's time limit) or an int >= 1")
    torch.set_num_threads(1)
    policy = load_policy(run_dir, seed)
    title = kwargs.pop("title", None) or (
        cfg.env_id if kwargs.get("blind")  # blind: nothing that names the run or the seed
        else f"{cfg.env_id}  {run_dir.name}  algo={cfg.algo}  seed {seed}  test episode {episode}")
    return render_rollout(cfg.env_id, policy, derive_seed(seed, STREAM_EVAL, episode), gif,
                          strip, env_kwargs=cfg.env_kwargs,
                          max_steps=max_steps or cfg.resolved_max_episode_steps(),
                          title=title, **kwargs)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m kspin.deep.render RUN_DIR --seed N --out gait.gif [...]``; exit status 2
    on bad input, 3 when no offscreen OpenGL context can be made."""
    p = argparse.ArgumentParser(
        prog="python -m kspin.deep.render",
        description="Render one test episode of a finished kspin.deep run (offscreen, CPU) "
                    "as a GIF and a filmstrip PNG, labelled with its gait.")
    p.add_argument("run_dir")
    p.add_argument("--seed", type=int, required=True, help="run seed whose policy to render")
    p.add_argument("--out", required=True, help="GIF path")
    p.add_argument("--strip", default=None, help="filmstrip PNG path (default: none)")
    p.add_argument("--episode", type=int, default=0,
                   help="test episode j (reset seed derive_seed(seed, 4, j)); default 0")
    p.add_argument("--frames", type=int, default=8, help="filmstrip frames (default 8)")
    p.add_argument("--burst", type=int, default=0,
                   help="filmstrip: also this many frames over 1 s from the middle of the "
                        "episode (default 0: none)")
    p.add_argument("--columns", type=int, default=None,
                   help="filmstrip frames per row (default: one row)")
    p.add_argument("--blind", action="store_true",
                   help="filmstrip header without the return and gait label (for labelling "
                        "by eye)")
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=240)
    p.add_argument("--fps", type=float, default=20.0,
                   help="GIF frames per second, shown at about real time (default 20)")
    p.add_argument("--max-gif-frames", type=int, default=300)
    p.add_argument("--max-steps", type=int, default=None,
                   help="stop the episode after this many steps (default: the run's limit)")
    args = p.parse_args(argv)
    try:
        trace, label = render_run(args.run_dir, args.seed, args.out, args.strip, args.episode,
                                  frames=args.frames, width=args.width, height=args.height,
                                  fps=args.fps, max_gif_frames=args.max_gif_frames,
                                  max_steps=args.max_steps, burst=args.burst,
                                  columns=args.columns, blind=args.blind)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RenderUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    if args.blind:
        print(f"seed {args.seed} episode {args.episode}: {trace.steps} steps")
        print(f"wrote {args.out}" + (f" and {args.strip}" if args.strip else ""))
        return 0
    print(f"seed {args.seed} episode {args.episode}: {trace.steps} steps, return "
          f"{trace.episode_return:.1f}, gait {label.label} ({label.rule})")
    print(f"wrote {args.out}" + (f" and {args.strip}" if args.strip else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
