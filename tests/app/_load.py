"""Three browsers on one task at once: scrubbing, editing and a generation, measured (issue #9, "Load").

One headless Chromium with three browser contexts (three separate viser
clients) opens the same task. For ``seconds`` each client, concurrently:

* scrubs the track timeline (types a frame into the slider's number box) and
  waits for the demo-video image to show that frame. The fixture's video
  carries its frame index as black/white cells (``draw_frame_code``), which a
  script in the page reads back from every image it is sent, so the latency is
  measured in the page: from the input event to the decoded image;
* edits fields that persist to ``task.json``, each client its own fields, each
  value distinct per step: client 0 marks bad track ranges (an append list),
  client 1 the generation seed and box0's placement goal bias, client 2 the
  render width and the instruction. Client 1 and 2 both edit the Generate tab;

while client 0 keeps a generation of two episodes running through the
Generate button. Every save of ``task.json`` is logged in order (by wrapping
the open workspace's ``save``), so afterwards each field's history on disk is
checked against what its client typed: every edit saved, in order, none undone
by another client's save, and the last one in the final file.

Server side, the app's own scrubbing figure is taken too (the one
``benchmarks/app.py`` targets): from the slider's ``GuiUpdateMessage``
arriving to the part poses flushed (``TrackPanel.show_frame`` returning).
Everything the app process prints (and its generation workers) is captured
as the server log and searched for tracebacks.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import re
import statistics
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from viser import _messages

from app.server import App
from pipeline.task import Task

from ._browser import ARGS, CHROMIUM, control
from ._fixture import CODE_CELLS, build_task
from .conftest import app_config

CLIENTS = 3
FRAMES = 120
BOUND_MS = 50.0
"""The app's scrubbing bound: slider move -> part poses flushed, p95 (``benchmarks/app.py``)."""
SHOW_TIMEOUT_S = 10.0
SCRUBS = 3  # timeline moves between two edits
CONFIRM_TIMEOUT_S = 10.0
GENERATION_TIMEOUT_S = 180.0
PACE_S = (
    0.1  # between one client's inputs: viser's browser side sends at most one GUI update per 50 ms
)
VIEWPORT = {"width": 800, "height": 600}  # the panel fits; a third fewer pixels to draw in software
GOAL_BIASES = tuple(round(0.05 * i, 2) for i in range(1, 20))

# Reads the frame index back from every demo-video image the page is sent, and notes
# when the scrub box got its input. Both use the page's clock.
OBSERVER_JS = """
(() => {
  if (window.__r2) return;
  const r2 = { shown: [], inputs: [] };
  window.__r2 = r2;
  // The images shown since the last input of frame f, or null before it had one.
  r2.since = (f) => {
    const inp = [...r2.inputs].reverse().find((i) => i.v === f);
    return inp ? { t: inp.t, shown: r2.shown.filter((s) => s.t >= inp.t) } : null;
  };
  const CELLS = %(cells)d;
  const canvas = document.createElement('canvas');
  const ctx = canvas.getContext('2d', { willReadFrequently: true });
  function read(img) {
    const w = img.naturalWidth, h = img.naturalHeight;
    if (!w || !h) return null;
    canvas.width = w; canvas.height = h;
    ctx.drawImage(img, 0, 0);
    const y = Math.floor(h / 20), bits = [];
    for (let i = 0; i < CELLS; i++) {
      const x = Math.floor((i + 0.5) * w / CELLS);
      const d = ctx.getImageData(x - 1, y - 1, 3, 3).data;
      let s = 0;
      for (let k = 0; k < d.length; k += 4) s += d[k] + d[k + 1] + d[k + 2];
      bits.push(s / 27 > 128 ? 1 : 0);
    }
    if (bits[0] !== 1 || bits[1] !== 0) return null;
    let f = 0, parity = 0;
    for (let i = 2; i < CELLS - 1; i++) { f = 2 * f + bits[i]; parity ^= bits[i]; }
    return parity === bits[CELLS - 1] ? f : null;
  }
  function isDemo(img) {
    const label = img.parentElement && img.parentElement.previousElementSibling;
    return !!label && label.textContent === 'Demo video';
  }
  async function seen(img) {
    try { await img.decode(); } catch (e) { return; }  // replaced before it was decoded
    const f = read(img);
    if (f !== null) r2.shown.push({ t: performance.now(), f: f });
  }
  function images(node) {
    if (!node.querySelectorAll) return [];
    return [...(node.tagName === 'IMG' ? [node] : []), ...node.querySelectorAll('img')];
  }
  new MutationObserver((mutations) => {
    for (const m of mutations) {
      const found = m.type === 'attributes' ? [m.target] : [...m.addedNodes].flatMap(images);
      for (const img of found) if (img.tagName === 'IMG' && isDemo(img)) seen(img);
    }
  }).observe(document,
             { subtree: true, childList: true, attributes: true, attributeFilter: ['src'] });
  function labelOf(el) {  // the label of the viser row an input sits in
    for (let a = el.parentElement, i = 0; a && i < 8; a = a.parentElement, i++) {
      const label = a.querySelector('label');
      if (label) return label.textContent;
    }
    return null;
  }
  document.addEventListener('input', (e) => {
    const el = e.target;
    if (el && el.tagName === 'INPUT' && labelOf(el) === 'Frame')
      r2.inputs.push({ t: performance.now(), v: Number(el.value) });
  }, true);
})();
"""

# Resolves to the ms from the last input of frame f to the first image showing it; to -1 once
# two other frames showed after it (the server's image renderer draws only the latest frame
# asked for, so a scrub another client's overtook never shows); false until either.
SHOWN_JS = """
(f) => {
  const since = window.__r2.since(f);
  if (!since) return false;
  const hit = since.shown.find((s) => s.f === f);
  if (hit) return Math.max(hit.t - since.t, 0.001);
  return since.shown.filter((s) => s.f !== f).length >= 2 ? -1 : false;
}
"""

SHOWN_SINCE_JS = """
(f) => {
  const since = window.__r2.since(f);
  return since ? since.shown.map((s) => s.f) : [];
}
"""

TYPE_JS = """
(el, text) => {
  el.focus();
  Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, 'value').set.call(el, text);
  el.dispatchEvent(new Event('input', { bubbles: true }));
}
"""


@dataclass(frozen=True)
class ClientFigures:
    """One browser's scrubbing under load.

    Attributes:
        client: 0, 1 or 2 (it scrubs the frames ``f % 3 == client``).
        page_ms: Slider input -> the page shows that frame's image, per scrub.
        server_ms: Slider message in -> part poses flushed, per scrub (the app's bound).
        image_ms: Slider message in -> the frame's video image drawn and sent (server side).
        overtaken: Scrubs whose image never came because another client's scrub
            came first (the image renderer draws only the latest frame asked for).
        missed: Scrubs whose frame never showed although nothing overtook them.
    """

    client: int
    page_ms: tuple[float, ...]
    server_ms: tuple[float, ...]
    image_ms: tuple[float, ...]
    overtaken: int
    missed: int


@dataclass(frozen=True)
class FieldCheck:
    """What one client typed into one field, against what reached ``task.json``.

    Attributes:
        name: The task.json field.
        client: Who edited it (nobody else did).
        made: Edits that reached the server (its widget showed the value).
        saved: Of those, how many were saved, in order, without being undone.
        expected: The last value typed.
        found: The value in the final ``task.json``.
        problems: Lost, reordered or undone edits, in words.
    """

    name: str
    client: int
    made: int
    saved: int
    expected: Any
    found: Any
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems and self.saved == self.made and self.found == self.expected


@dataclass(frozen=True)
class LoadResult:
    """Everything measured in one load run."""

    seconds: float
    clients: tuple[ClientFigures, ...]
    fields: tuple[FieldCheck, ...]
    generations: tuple[str, ...]
    server_errors: tuple[str, ...]
    inconsistencies: tuple[str, ...]
    dropped_inputs: int
    cpu: CpuShare
    crossed: tuple[str, ...] = ()
    """Two clients' scrubs that crossed on the way (viser's limit, not the app's; see
    :func:`_consistency`): reported, not failed."""

    @property
    def bound_judged(self) -> bool:
        """Whether the machine was quiet enough for the latency bound to mean something."""
        return self.cpu.others_share <= OTHERS_MAX

    @property
    def edits_made(self) -> int:
        return sum(f.made for f in self.fields)

    @property
    def edits_saved(self) -> int:
        return sum(f.saved for f in self.fields)

    @property
    def server_ms(self) -> tuple[float, ...]:
        """Every client's server-side scrub latencies together (the figure the bound is for)."""
        return tuple(ms for c in self.clients for ms in c.server_ms)

    def failures(self, bound_ms: float = BOUND_MS) -> list[str]:
        """What the run got wrong; empty when it passed (the test's and the benchmark's verdict).

        ``bound_ms``: the scrub latency bound judged (the app's figure by default).
        """
        out = [f"server log: {e}" for e in self.server_errors]
        if not self.generations or any(g != "done" for g in self.generations):
            out.append(f"generation runs: {list(self.generations)}")
        for f in self.fields:
            if not f.made:
                out.append(f"{f.name}: no edit made")
            elif not f.ok:
                out.append(
                    f"{f.name}: {f.saved}/{f.made} saved, {f.found!r} != {f.expected!r}, {f.problems}"
                )
        out.extend(self.inconsistencies)
        if self.dropped_inputs:
            out.append(f"{self.dropped_inputs} input(s) never reached the server")
        for c in self.clients:
            if c.missed:
                out.append(f"client {c.client}: {c.missed} scrub(s) never showed")
            if len(c.page_ms) < 3 or len(c.server_ms) < 3:
                out.append(f"client {c.client}: too few scrubs measured")
        if self.bound_judged and not _p95(self.server_ms) <= bound_ms:
            out.append(f"scrub p95 {_p95(self.server_ms):.0f} ms over the {bound_ms:.0f} ms bound")
        return out

    def summary(self) -> str:
        """The figures as one block, each next to its target."""
        lines = [
            f"== app under load: {CLIENTS} browser clients (contexts of one headless Chromium) scrubbing and "
            f"editing one task for {self.seconds:.0f} s while a generation runs (2 shared CPU cores; "
            "timings are contended) =="
        ]
        for c in self.clients:
            lines.append(
                f"client {c.client}: slider -> poses flushed (server) {_stats(c.server_ms)} | "
                f"-> image sent (server) {_stats(c.image_ms)} | -> image shown (page) "
                f"{_stats(c.page_ms)} | overtaken {c.overtaken}, missed {c.missed}"
            )
        verdict = "OK" if _p95(self.server_ms) <= BOUND_MS else "MISSED"
        if not self.bound_judged:
            verdict += (
                f" (not judged: other processes took {100 * self.cpu.others_share:.0f}% of the CPU)"
            )
        lines.append(
            f"all clients, slider -> poses flushed (server): {_stats(self.server_ms)}   "
            f"bound <= {BOUND_MS:.0f} ms p95  {verdict}"
        )
        lines.append(
            "  (the page figure adds three headless Chromiums drawing WebGL in software on the same "
            "cores: no target)"
        )
        lines.append(
            f"CPU over {self.cpu.wall_s:.0f} s on {self.cpu.cores} cores: this run (app, browsers, render "
            f"workers) {self.cpu.ours_s:.0f} core-s, other processes {self.cpu.others_s:.0f} core-s "
            f"({100 * self.cpu.others_share:.0f}% of the machine; the bound is judged at <= {100 * OTHERS_MAX:.0f}%)"
        )
        lines.append(
            f"edits: {self.edits_made} made, {self.edits_saved} found saved in order in task.json, "
            f"final values {sum(f.found == f.expected for f in self.fields)}/{len(self.fields)} fields right "
            f"({', '.join(f'{f.name} {f.saved}/{f.made}' for f in self.fields)})   target: none lost"
        )
        for f in self.fields:
            lines.extend(f"  {f.name}: {p}" for p in f.problems)
        done = sum(g == "done" for g in self.generations)
        lines.append(
            f"generations: {len(self.generations)} run(s) of 2 episodes through the Generate button, "
            f"{done} done   target: all done"
        )
        lines.append(
            f"server log: {len(self.server_errors)} exception(s)   target: 0"
            + "".join(f"\n  {e}" for e in self.server_errors[:10])
        )
        lines.append(
            f"after the load: {len(self.inconsistencies)} disagreement(s) between slider, scene and images, "
            f"{self.dropped_inputs} input(s) lost on the way   target: 0, 0"
            + "".join(f"\n  {i}" for i in self.inconsistencies)
        )
        if self.crossed:
            lines.append(
                f"crossed scrubs (viser echoes a client's update to every client but that one): "
                f"{len(self.crossed)}" + "".join(f"\n  {i}" for i in self.crossed)
            )
        failures = self.failures()
        lines.append(
            "verdict: " + ("PASS" if not failures else f"FAIL ({len(failures)} problem(s))")
        )
        return "\n".join(lines)


def _p95(xs: tuple[float, ...]) -> float:
    return float(np.percentile(xs, 95)) if xs else float("nan")


def _stats(xs: tuple[float, ...]) -> str:
    if not xs:
        return "no samples"
    return f"p50 {statistics.median(xs):.0f} ms, p95 {_p95(xs):.0f} ms (n={len(xs)})"


# CPU accounting: the bound is judged only on a machine this run has (nearly) to itself.
OTHERS_MAX = 0.25
"""Most of the machine's CPU other processes may take for the latency bound to be judged."""


@dataclass(frozen=True)
class CpuShare:
    """CPU used during the run: by this process and what it started (browsers, workers), and by the rest."""

    wall_s: float
    cores: int
    ours_s: float
    others_s: float

    @property
    def others_share(self) -> float:
        return self.others_s / max(self.cores * self.wall_s, 1e-9)


def _busy_s() -> float:
    """CPU seconds the whole machine has been busy since boot (``/proc/stat``)."""
    with open("/proc/stat") as f:
        user, nice, system, _idle, _iowait, irq, softirq, steal = (
            int(v) for v in f.readline().split()[1:9]
        )
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def _descendants_cpu() -> dict[tuple[int, int], float]:
    """CPU seconds so far of every process below this one, keyed by (pid, start time)."""
    tick = os.sysconf("SC_CLK_TCK")
    rows = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        # After the name: state, ppid, ... utime, stime (stat fields 14, 15), ... starttime (22).
        cpu = (int(fields[11]) + int(fields[12])) / tick
        rows[int(entry)] = (int(fields[1]), cpu, int(fields[19]))
    mine: set[int] = set()
    frontier = {os.getpid()}
    while frontier:
        frontier = {pid for pid, (ppid, _, _) in rows.items() if ppid in frontier} - mine
        mine |= frontier
    return {(pid, rows[pid][2]): rows[pid][1] for pid in mine}


@contextlib.contextmanager
def cpu_share(into: list[CpuShare], every_s: float = 0.5) -> Iterator[None]:
    """Account the block's CPU: this process's, its descendants' (sampled every ``every_s``), the rest.

    Descendants are sampled rather than taken from ``os.times``: a browser's
    helper processes outlive the parent that would reap them, so their time
    never reaches this process.
    """
    wall, busy, own = time.monotonic(), _busy_s(), time.process_time()
    before = _descendants_cpu()
    seen: dict[tuple[int, int], float] = {}
    stop = threading.Event()

    def sample() -> None:
        while True:
            seen.update(_descendants_cpu())
            if stop.wait(every_s):
                return

    sampler = threading.Thread(target=sample, name="r2r2r-load-cpu", daemon=True)
    sampler.start()
    try:
        yield
    finally:
        stop.set()
        sampler.join()
        ours = time.process_time() - own + sum(v - before.get(k, 0.0) for k, v in seen.items())
        total = _busy_s() - busy
        into.append(
            CpuShare(time.monotonic() - wall, os.cpu_count() or 1, ours, max(0.0, total - ours))
        )


# The server log.
ERROR_LINE = re.compile(r"Traceback \(most recent call last\)|^\S*(Error|Exception)\b|^r2r2r app: ")


@contextlib.contextmanager
def server_log(path: Path) -> Iterator[Path]:
    """Send everything this process (and what it starts) prints to ``path``, and log records too."""
    sys.stdout.flush()
    sys.stderr.flush()
    stream = open(path, "a", buffering=1, encoding="utf-8")  # noqa: SIM115 - closed below
    saved_fds = os.dup(1), os.dup(2)
    saved_streams = sys.stdout, sys.stderr
    handler = logging.StreamHandler(stream)
    handler.setLevel(logging.WARNING)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    os.dup2(stream.fileno(), 1)
    os.dup2(stream.fileno(), 2)
    sys.stdout = sys.stderr = stream
    logging.getLogger().addHandler(handler)
    try:
        yield path
    finally:
        logging.getLogger().removeHandler(handler)
        stream.flush()
        sys.stdout, sys.stderr = saved_streams
        os.dup2(saved_fds[0], 1)
        os.dup2(saved_fds[1], 2)
        for fd in saved_fds:
            os.close(fd)
        stream.close()


def errors_in(log: str) -> list[str]:
    """Lines of a server log that report an exception (or an ERROR log record)."""
    return [
        line
        for line in log.splitlines()
        if ERROR_LINE.search(line) or line.startswith(("ERROR ", "CRITICAL "))
    ]


# The task.
def load_task(root: Path) -> Path:
    """The fixture task with a frame-coded video, set to generate 2 episodes with 1 worker."""
    ws = build_task(root, name="load", frames=FRAMES, plans=3, plan_steps=10, frame_code=True)
    task = ws.load()
    task.generate.episodes = task.plan.episodes = 2
    task.generate.workers = 1
    ws.save(task)
    return ws.root


def _bad(t: Task) -> tuple[tuple[str, int, int], ...]:
    return tuple((b.part, b.frames.start, b.frames.stop) for b in t.track.bad)


def _goal_bias(t: Task) -> float | None:
    p = t.plan.placements.get("box0")
    return None if p is None else round(p.goal_bias, 4)


FIELDS: dict[str, tuple[int, Callable[[Task], Any]]] = {
    "track.bad": (0, _bad),
    "generate.seed": (1, lambda t: t.generate.seed),
    "plan.placements.box0.goal_bias": (1, _goal_bias),
    "render.width": (2, lambda t: t.render.width),
    "instruction": (2, lambda t: t.instruction),
}


@dataclass
class _Recorder:
    """What the server saw: slider messages, poses flushed, task.json saves (all on perf_counter)."""

    arrivals: list[tuple[float, int]] = field(default_factory=list)
    shown: list[tuple[float, int]] = field(default_factory=list)
    drawn: list[tuple[float, int]] = field(default_factory=list)
    saves: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def server_ms(self, client: int, what: str = "shown") -> list[float]:
        """Per slider message of ``client``: ms until its frame's poses were flushed (or image drawn, ...)."""
        with self.lock:
            arrivals, done = list(self.arrivals), list(getattr(self, what))
        out = []
        for t, f in arrivals:
            if f % CLIENTS != client:
                continue
            end = next((s for s, g in done if g == f and s >= t), None)
            if end is not None:
                out.append(1000.0 * (end - t))
        return out


def _logged(
    fn: Callable[[int], None], log: list[tuple[float, int]], lock: threading.Lock
) -> Callable[[int], None]:
    """``fn(frame)``, then ``(time, frame)`` appended to ``log``: when a frame was done."""

    def wrapped(frame: int) -> None:
        fn(frame)
        with lock:
            log.append((time.perf_counter(), int(frame)))

    return wrapped


def _instrument(app: App, rec: _Recorder) -> None:
    track: Any = app.panels["track"]
    slider_uuid = track.slider._impl.uuid

    def on_message(client_id: Any, message: _messages.GuiUpdateMessage) -> None:
        del client_id
        if message.uuid == slider_uuid and "value" in message.updates:
            with rec.lock:
                rec.arrivals.append((time.perf_counter(), int(message.updates["value"])))

    # First in line, so the time is taken before viser hands the callback to its threads.
    handlers = app.server._websock_server._incoming_handlers
    handlers.setdefault(_messages.GuiUpdateMessage, []).insert(0, on_message)  # type: ignore[arg-type]

    track.show_frame = _logged(track.show_frame, rec.shown, rec.lock)
    track._draw_image = _logged(track._draw_image, rec.drawn, rec.lock)

    state = app.state
    assert state is not None
    ws = state.ws
    save = ws.save

    def logged_save(task: Task) -> None:
        save(task)  # TaskState.edit calls this under its lock, so the log is in write order
        rec.saves.append((time.perf_counter(), {k: get(task) for k, (_, get) in FIELDS.items()}))

    object.__setattr__(ws, "save", logged_save)  # Workspace is a frozen dataclass


# The clients.
@dataclass
class _Client:
    index: int
    page: Any
    app: App
    deadline: float
    rng: np.random.Generator
    page_ms: list[float] = field(default_factory=list)
    overtaken: int = 0
    missed: list[tuple[int, tuple[int, ...]]] = field(default_factory=list)
    """Scrubs whose frame never showed: the frame, and those the page showed since."""
    dropped: int = 0
    tab: str = ""
    last_frame: int = -1
    scrubbed: list[int] = field(default_factory=list)
    typed: dict[str, list[Any]] = field(default_factory=dict)

    @property
    def track(self) -> Any:
        return self.app.panels["track"]

    async def show_tab(self, name: str) -> None:
        if self.tab != name:
            await self.page.get_by_role("tab", name=name, exact=True).click()
            self.tab = name

    async def scrub(self) -> None:
        """Type a frame of this client's into the timeline box; time it until the page shows it."""
        await self.show_tab("Track")
        frames = [f for f in range(self.index or CLIENTS, FRAMES, CLIENTS) if f != self.last_frame]
        f = int(self.rng.choice(frames))
        self.last_frame = f
        self.scrubbed.append(f)
        # Set in one step: a fill selects the text, then types, and the other clients'
        # scrubs rewrite the (shared) box in between, so the digits would be appended.
        await control(self.page, "Frame").evaluate(TYPE_JS, str(f))
        try:
            shown = await self.page.wait_for_function(
                SHOWN_JS, arg=f, polling=20, timeout=1000 * SHOW_TIMEOUT_S
            )
        except Exception as exc:  # playwright's TimeoutError
            if "Timeout" not in type(exc).__name__:
                raise
            self.missed.append((f, tuple(await self.page.evaluate(SHOWN_SINCE_JS, f))))
            return
        ms = float(await shown.json_value())
        if ms < 0:
            self.overtaken += 1
        else:
            self.page_ms.append(ms)

    async def scrubs(self) -> None:
        for _ in range(SCRUBS):
            await self.scrub()
            await asyncio.sleep(PACE_S)

    async def put(self, label: str, text: str, on_server: Callable[[], bool], key: str) -> bool:
        """Type ``text`` into a widget; True once the server's widget has it."""
        box = control(self.page, label)
        await box.fill(text)
        await box.press(key)
        if await until(on_server, CONFIRM_TIMEOUT_S):
            return True
        self.dropped += 1
        return False

    async def edit(
        self, name: str, label: str, value: Any, on_server: Callable[[], bool], key: str = "Tab"
    ) -> None:
        """One edit of task.json field ``name``: type it, and once the server has it, wait for the save."""
        if await self.put(label, str(value), on_server, key):
            self.typed.setdefault(name, []).append(value)
            await until(_saved(self.app, name, value), CONFIRM_TIMEOUT_S)


async def until(predicate: Callable[[], Any], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        await asyncio.sleep(0.02)
    return bool(predicate())


def _saved(app: App, name: str, value: Any) -> Callable[[], bool]:
    state = app.state
    assert state is not None
    get = FIELDS[name][1]
    return lambda: get(state.task) == value


async def _client0(c: _Client, generations: list[Any]) -> None:
    """Scrubs, marks bad ranges of box0 (a new one each step) and keeps a generation running."""
    track = c.track
    gen: Any = c.app.panels["generate"]
    k = 0
    bad: list[tuple[str, int, int]] = []
    while time.monotonic() < c.deadline:
        if not gen.controls.job.running and c.deadline - time.monotonic() > 10:
            await c.show_tab("Generate")
            before = gen.controls.job.status
            await c.page.get_by_role("button", name="Generate", exact=True).click()
            if await until(lambda b=before: gen.controls.job.status is not b, CONFIRM_TIMEOUT_S):
                generations.append(gen.controls.job.status)
            else:
                c.dropped += 1
        await c.scrubs()
        start, stop = k % (FRAMES - 4), k % (FRAMES - 4) + 2 + k // (FRAMES - 4)
        k += 1
        if not (
            await c.put("Start", str(start), lambda s=start: int(track.bad_start.value) == s, "Tab")
            and await c.put(
                "Stop (excl.)", str(stop), lambda s=stop: int(track.bad_stop.value) == s, "Tab"
            )
        ):
            continue
        await c.page.get_by_role("button", name="Mark range bad for part").click()
        entry = ("box0", start, stop)
        if await until(_saved(c.app, "track.bad", (*bad, entry)), CONFIRM_TIMEOUT_S):
            bad.append(entry)
            c.typed.setdefault("track.bad", []).append(tuple(bad))
        else:
            c.dropped += 1
            state = c.app.state
            assert state is not None
            bad = list(_bad(state.task))  # whatever it is now, so the next step can be checked
        await asyncio.sleep(PACE_S)


async def _client1(c: _Client) -> None:
    """Scrubs, and edits the generation seed and box0's goal bias in turn."""
    gen: Any = c.app.panels["generate"]
    placement: Any = c.app.panels["placement"]
    k = 0
    while time.monotonic() < c.deadline:
        await c.scrubs()
        if k % 2 == 0:
            await c.show_tab("Generate")
            seed = 1000 + k
            await c.edit("generate.seed", "Seed", seed, lambda s=seed: int(gen.seed.value) == s)
        else:
            await c.show_tab("Placement")
            bias = GOAL_BIASES[(k // 2) % len(GOAL_BIASES)]
            await c.edit(
                "plan.placements.box0.goal_bias",
                "Goal bias",
                bias,
                lambda b=bias: abs(float(placement.goal_bias.value) - b) < 1e-6,
                key="Enter",
            )
        k += 1
        await asyncio.sleep(PACE_S)


async def _client2(c: _Client) -> None:
    """Scrubs, and edits the render width and the instruction in turn."""
    gen: Any = c.app.panels["generate"]
    picker: Any = c.app.picker
    k = 0
    while time.monotonic() < c.deadline:
        await c.scrubs()
        if k % 2 == 0:
            await c.show_tab("Generate")
            width = 160 + k
            await c.edit(
                "render.width",
                "Resolution (w, h)",
                width,
                lambda w=width: int(gen.resolution.value[0]) == w,
            )
        else:
            await c.show_tab("Tasks")
            text = f"load test: client 2, edit {k}"
            await c.edit(
                "instruction", "Instruction", text, lambda s=text: picker.instruction.value == s
            )
        k += 1
        await asyncio.sleep(PACE_S)


async def _generations_end(app: App, runs: list[Any], timeout: float) -> list[str]:
    """Wait for the last generation run to end; each run's end state, in words."""
    gen: Any = app.panels["generate"]
    await until(lambda: not gen.controls.job.running, timeout)
    return [r.state if r.state != "failed" else f"failed: {r.message[:160]}" for r in runs]


async def _drive(
    app: App, seconds: float, seed: int
) -> tuple[list[_Client], list[str], list[str], list[tuple[int, int]]]:
    from playwright.async_api import async_playwright

    async with async_playwright() as pw:
        browser = await pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            pages = []
            for _ in range(CLIENTS):
                context = await browser.new_context(viewport=VIEWPORT)  # type: ignore[arg-type]
                await context.add_init_script(OBSERVER_JS % {"cells": CODE_CELLS})
                pages.append(await context.new_page())
            for page in pages:
                await page.goto(app.url)
            for page in pages:
                await page.get_by_text("Open: load").wait_for(timeout=120_000)
            start = time.monotonic()
            clients = [
                _Client(i, page, app, start + seconds, np.random.default_rng(seed + i))
                for i, page in enumerate(pages)
            ]
            for c in clients:
                await c.show_tab("Track")
            runs: list[Any] = []
            await asyncio.gather(
                _client0(clients[0], runs), _client1(clients[1]), _client2(clients[2])
            )
            ended = await _generations_end(app, runs, GENERATION_TIMEOUT_S)
            await asyncio.sleep(1.5)  # let the last saves and images land
            inconsistencies, crossed = await _consistency(app, clients)
            return clients, ended, inconsistencies, crossed
        finally:
            await browser.close()


async def _consistency(app: App, clients: list[_Client]) -> tuple[list[str], list[tuple[int, int]]]:
    """After the load: do the slider, the 3D parts and every page's image agree on one frame?

    Returns the disagreements, and the ``(client, frame)`` scrubs that crossed another's:
    viser sends a client's slider update to every client but that one, so when client A's
    update reaches the server just before B's, B's page is left on A's frame while the server
    holds B's own last one (and A's frame, overtaken by one image only, never shows on A's
    page). That is viser's sync, seen under load in CI; any other disagreement fails.
    """
    track: Any = app.panels["track"]
    frame = int(track.slider.value)
    out = []
    crossed: list[tuple[int, int]] = []
    for p, handle in enumerate(track.frame_handles):
        if not np.allclose(handle.position, track.pose_at(frame, p)[4:], atol=1e-9):
            out.append(f"part {p} in the 3D view is not at the slider's frame {frame}")
    for c in clients:
        await c.show_tab("Track")
    await asyncio.sleep(0.5)
    for c in clients:
        shown = await c.page.evaluate(
            "() => { const s = window.__r2.shown; return s.length ? s[s.length - 1].f : null; }"
        )
        thumb = await c.page.locator("[role=slider]").first.get_attribute("aria-valuenow")
        if shown != frame:
            out.append(f"client {c.index}'s image shows frame {shown}, the slider is at {frame}")
        if thumb is None or int(float(thumb)) != frame:
            other = int(float(thumb)) if thumb is not None else None
            by = [d.index for d in clients if d is not c and other in d.scrubbed[-SCRUBS:]]
            if c.scrubbed and c.scrubbed[-1] == frame and other is not None and by:
                crossed.append((by[0], other))
                continue
            out.append(f"client {c.index}'s slider shows {thumb}, the server's is at {frame}")
    return out, crossed


def _crossed_midway(clients: list[_Client]) -> list[tuple[int, int]]:
    """The ``(client, frame)`` scrubs that never showed because another client's crossed them.

    The crossing :func:`_consistency` finds at the end happens mid-run too: a client's frame,
    overtaken by one image of another client's scrub, never shows on its page, and if no
    other scrub follows within the wait (the others' last ones done), its page shows nothing
    after but that one frame. Seen once in a clean-clone CI run, under the full suite.
    """
    return [
        (c.index, f)
        for c in clients
        for f, since in c.missed
        if len(set(since)) == 1 and any(since[0] in d.scrubbed for d in clients if d is not c)
    ]


def _check_fields(app: App, clients: list[_Client], rec: _Recorder) -> list[FieldCheck]:
    """Each field's history on disk against what its client typed (each edit was seen saved)."""
    state = app.state
    assert state is not None
    on_disk = state.ws.load()
    checks = []
    for name, (who, get) in FIELDS.items():
        typed = clients[who].typed.get(name, [])
        problems: list[str] = []
        at, saved = -1, 0  # the last edit matched in the history, and how many were
        for value in _changes([values[name] for _, values in rec.saves]):
            nxt = next((i for i in range(at + 1, len(typed)) if typed[i] == value), None)
            if nxt is not None:
                at, saved = nxt, saved + 1
            elif at >= 0 and value != typed[at]:  # (before the first edit: the initial value)
                problems.append(
                    f"task.json went back to {value!r} after {typed[at]!r} was saved: an edit was undone"
                )
        if saved < len(typed):
            problems.append(f"{len(typed) - saved} edit(s) never saved in order")
        if get(state.task) != get(on_disk):
            problems.append("the app's task and task.json disagree")
        checks.append(
            FieldCheck(
                name,
                who,
                made=len(typed),
                saved=saved,
                expected=typed[-1] if typed else None,
                found=get(on_disk) if typed else None,
                problems=tuple(problems),
            )
        )
    return checks


def _changes(values: list[Any]) -> list[Any]:
    out: list[Any] = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


def run_load(root: Path, *, seconds: float = 60.0, seed: int = 0) -> LoadResult:
    """Build the task under ``root``, serve it, drive three browsers on it, and check what happened."""
    task_root = load_task(root / "load")
    rec = _Recorder()
    log_path = root / "server.log"
    cpu: list[CpuShare] = []
    with cpu_share(cpu), server_log(log_path):
        app = App(app_config(root, poll_s=0.2), task=task_root)
        try:
            _instrument(app, rec)
            clients, runs, inconsistencies, crossed = asyncio.run(_drive(app, seconds, seed))
            midway = _crossed_midway(clients)
            fields = _check_fields(app, clients, rec)
        finally:
            app.close()
    log = log_path.read_text(encoding="utf-8", errors="replace")
    return LoadResult(
        seconds=seconds,
        clients=tuple(
            ClientFigures(
                c.index,
                page_ms=tuple(c.page_ms),
                server_ms=tuple(rec.server_ms(c.index)),
                image_ms=tuple(rec.server_ms(c.index, "drawn")),
                overtaken=c.overtaken,
                missed=len([f for f, _ in c.missed if (c.index, f) not in {*crossed, *midway}]),
            )
            for c in clients
        ),
        fields=tuple(fields),
        generations=tuple(runs),
        server_errors=tuple(errors_in(log)),
        inconsistencies=tuple(inconsistencies),
        dropped_inputs=sum(c.dropped for c in clients),
        cpu=cpu[0],
        crossed=tuple(
            f"client {a}'s scrub to frame {f} crossed another client's: that one's page kept it"
            for a, f in crossed
        )
        + tuple(
            f"client {a}'s scrub to frame {f} crossed another client's mid-run: its page showed "
            "only that one's frame after it"
            for a, f in midway
        ),
    )
