"""Loopback fuzz of `deva-bench serve` (issue 13, defects 6 and 7).

A real `deva-bench serve --policy zero --mapping openpi_libero` process is sent over 1,000 malformed
frames (random bytes, truncated msgpack, wrong types, huge containers, deep nesting, NaN/inf keys and
episode fields, mapping collisions, text frames, and six ~31 MiB frames, the issue's map of empty
maps first, plus one over the 32 MiB limit) by three loopback clients (200 frames/s together, at
nice 10 so that their own CPU does not count as the server's latency, for at least 8 s), while a
well-behaved `RemotePolicy` in a separate process keeps stepping (>= 1,000 requests measured during
the fuzz, after a quiet phase reported for comparison).

Asserted: every bad frame got a text frame and a 1003/1009 close (never 1011, never a bare close);
the good client's p99 round trip stayed under 50 ms and its slowest request under 1 s (before the
fix: 14.5 s; a p99 alone misses a freeze, during which few requests are made); the server's peak RSS
(VmHWM) grew by less than 200 MB (before: +2.3 GB); it logged no traceback. The measured numbers are
printed (run with `-s`); see docs/remote.md.
"""
import json
import os
import re
import struct
import subprocess
import sys
import threading
import time

import msgpack
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from conftest import REPO, cli_env, deva_cmd
from deva_bench.policy.remote import codec

MIN_BAD_FRAMES, MIN_GOOD_REQUESTS = 1000, 1000
QUIET_S, MIN_FUZZ_S, MAX_FUZZ_S = 2.0, 8.0, 90.0
PROGRESS_EVERY = 100  # the good client reports its count this often, so a count read lags by up to this
FUZZERS, FUZZ_RATE, FUZZ_NICE = 3, 200.0, 10  # loopback clients, bad frames per second (together), their nice
P99_LIMIT_MS, MAX_STALL_MS, RSS_LIMIT_MB = 50.0, 1000.0, 200.0
HUGE = 31 * 2**20
ALLOWED_CLOSES = {1003, 1009}

# The good client: a real RemotePolicy stepping an openpi-LIBERO observation every ~3 ms, a new
# episode every 50 steps; prints "ready" after warm-up, then on "stop" (stdin) its samples as JSON.
GOOD_CLIENT = r"""
import json, select, sys, time
import numpy as np
from deva_bench.policy.base import EpisodeInfo
from deva_bench.policy.remote.client import RemotePolicy
client = RemotePolicy(url=sys.argv[1], action_dim=7, mapping="openpi_libero", retries=0, timeout=30)
rng = np.random.default_rng(0)
obs = {"images": {c: rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for c in ("agentview", "robot0_eye_in_hand")},
       "state": np.zeros(8), "instruction": "put the bowl on the plate"}
for _ in range(30):
    client.act([0], [obs])
print("ready", flush=True)
samples, n = [], 0
while not select.select([sys.stdin], [], [], 0)[0]:
    if n % 50 == 0:
        client.reset(0, EpisodeInfo("libero_goal", 1, "t", obs["instruction"], 7, n))
    t = time.perf_counter()
    [a] = client.act([0], [obs])
    samples.append((time.time(), (time.perf_counter() - t) * 1e3))
    assert a.shape == (1, 7) and a[0, -1] == -1.0
    n += 1
    if n % int(sys.argv[2]) == 0:
        print("n", n, flush=True)
    time.sleep(0.001)
print(json.dumps(samples), flush=True)
"""


def nd(dtype, shape, data):
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


def pack(obj):
    """msgpack-numpy, but also for the hand-made entries our encoder would refuse."""
    return msgpack.packb(obj, default=codec._encode_default)


def good_wire(size=16):
    img = np.zeros((size, size, 3), np.uint8)
    return {"observation/image": img, "observation/wrist_image": img, "observation/state": np.zeros(8),
            "prompt": "pick it up"}


def episode(**kw):
    return {"suite": "libero_goal", "task": 0, "task_name": "t", "instruction": "i", "seed": 0, "episode": 0, **kw}


def nested(depth, open_=b"\x91", leaf=b"\xc0"):
    return open_ * depth + leaf


def small_frames(rng):
    """~1,100 malformed frames, each answered by the server in well under a millisecond."""
    frames = []
    real = codec.packb({**good_wire(), "__deva_episode__": episode()})
    for _ in range(450):  # random bytes
        frames.append(("random", rng.integers(0, 256, int(rng.integers(1, 4096)), dtype=np.uint8).tobytes()))
    for _ in range(300):  # truncated msgpack of a real observation
        frames.append(("truncated", real[:int(rng.integers(1, len(real) - 1))]))
    for _ in range(60):  # text frames
        frames.append(("text", "".join(map(chr, rng.integers(32, 0x2FFF, int(rng.integers(0, 300)))))))
    bad_values = [None, 1, -1.5, float("nan"), float("inf"), "x", b"x", [], [1, 2], {}, {"a": 1}, True,
                  nd("|O", [1], b"x"), nd("<c16", [1], b"x" * 16), nd("V8", [1], b"x" * 8),
                  nd("M8[s]", [1], b"x" * 8),
                  nd("nope", [1], b"x"), nd(123, [1], b"x"), nd("<f8" * 10, [1], b"x"), nd("|u1", [3, 3], b"x" * 10),
                  nd("|u1", [-1], b"x"), nd("|u1", "3", b"xxx"), nd("|u1", [True], b"x"), nd("|u1", [1] * 40, b"x"),
                  nd("|u1", [2], "xx"), nd("|u1", [2**62, 2**62], b"x"), np.zeros((8, 8), np.uint8),
                  np.zeros((8, 8, 3), np.float32), np.zeros((2, 2, 2, 3), np.uint8), np.array(["a", "b"]),
                  {b"__npgeneric__": True, b"data": 1000, b"dtype": "|i1"},
                  {b"__npgeneric__": True, b"data": "x", b"dtype": "<f4"}, {b"__npgeneric__": True, b"dtype": "<f4"}]
    for key in ("observation/image", "observation/wrist_image", "observation/state", "prompt"):
        for v in bad_values:  # wrong types in every mapped key
            if not (key == "prompt" and isinstance(v, str)):
                frames.append((f"wrong-type {key}", pack({**good_wire(), key: v})))
    for top in ([1, 2], 3, "s", None, float("nan"), b"bin", True):  # not a map
        frames.append(("not a map", msgpack.packb(top)))
    for bad in (float("nan"), float("inf"), float("-inf"), 1e308 * 10, "x", None, [1], {}, True, 1.5):
        for field in ("task", "seed", "episode"):  # NaN/inf and wrong types in the episode key
            wire = {**good_wire(), "__deva_episode__": episode(**{field: bad})}
            frames.append((f"episode {field}", codec.packb(wire)))
    for ep in ([1], "x", {}, episode(suite=3), episode(extra=[1]), episode(extra={"a": {"b": 1}}),
               episode(extra={1: 2}), episode(extra={"a": [1, 2]}), episode(task_name=None),
               {k: v for k, v in episode().items() if k != "seed"}):
        frames.append(("episode shape", codec.packb({**good_wire(), "__deva_episode__": ep})))
    for key in ("images", "state", "instruction"):  # wire keys colliding with the mapping
        for v in (5, "x", {}, {"agentview": 1}, np.zeros(3)):
            frames.append((f"collision {key}", codec.packb({**good_wire(), key: v})))
    for keys in ([float("nan")], [float("inf"), float("-inf")], [1, 2], [None], [True], [b"k"], [1.5, "a"]):
        frames.append(("non-str keys", msgpack.packb({**{k: 1 for k in keys}, "prompt": "x"})))  # NaN/inf in keys
        frames.append(("nested non-str keys", msgpack.packb({"observation/image": dict.fromkeys(keys, 1), "prompt": "x"})))
    frames.append(("nan key in extra", msgpack.packb({**{k: 1 for k in ("prompt",)},
                                                      "__deva_episode__": {**episode(), "extra": {float("nan"): 1}}})))
    for header in (b"\xdd", b"\xdf", b"\xdb", b"\xc6"):  # 4 G entries/bytes claimed by a short frame
        for tail in (b"", b"\x80" * 100, b"\xc0" * 5000):
            frames.append(("huge header", header + b"\xff\xff\xff\xff" + tail))
    for n in (1025, 70000):  # container lengths over the limits, sent in full
        frames.append(("long array", msgpack.packb({"prompt": "x", "k": [0] * n})))
    frames.append(("many keys", msgpack.packb({f"k{i}": 0 for i in range(300)})))
    frames.append(("long string", msgpack.packb({"prompt": "x" * 70000})))
    for _ in range(10):  # entry budget: 100 x 1000 small lists
        frames.append(("entry budget", b"\x81\xa1k\xdc\x00\x64" + (b"\xdc\x03\xe8" + b"\x90" * 1000) * 100))
    for depth in (100, 1000, 1500, 5000, 100_000):  # deep nesting
        frames.append(("deep arrays", nested(depth)))
        frames.append(("deep maps", nested(depth, b"\x81\xa1a")))
        frames.append(("deep in a key", b"\x81\xa6prompt" + nested(depth)))
    for ext in (msgpack.ExtType(1, b"x"), msgpack.Timestamp(1, 0), msgpack.ExtType(5, b"")):
        frames.append(("ext type", msgpack.packb({"prompt": ext})))
    return frames


def huge_frames():
    """Six ~31 MiB frames (the issue's map of empty maps first) and one over the 32 MiB limit."""
    n = HUGE // 6
    entries = np.empty((n, 6), np.uint8)  # {uint32 i: {}} for i < n
    entries[:, 0], entries[:, 5] = 0xCE, 0x80
    entries[:, 1:5] = np.arange(n, dtype=">u4").view(np.uint8).reshape(n, 4)
    rng = np.random.default_rng(1)
    bin_frame = pack({**good_wire(), "observation/state": "not an array", "blob": b"x" * (HUGE - 1000)})
    return [("31 MiB map of empty maps", b"\xdf" + struct.pack(">I", n) + entries.tobytes()),
            ("31 MiB array of empty maps", b"\xdd" + struct.pack(">I", HUGE) + b"\x80" * HUGE),
            ("30 MB of nested lists",  # 30 M lists, each within max_array_len: the entry count refuses it
             b"\x81\xa1k\xdc\x03\xe8" + (b"\xdc\x00\x1e" + (b"\xdc\x03\xe8" + b"\x90" * 1000) * 30) * 1000),
            ("31 MiB random", rng.integers(0, 256, HUGE, dtype=np.uint8).tobytes()),
            ("31 MiB text", "x" * HUGE),
            ("31 MiB bin, bad state", bin_frame),
            ("33 MiB frame", b"\xc6" + struct.pack(">I", 33 * 2**20) + b"\x00" * (33 * 2**20))]


def send_bad(url, payload):
    """One bad frame on a fresh connection -> (reply text or None, close code)."""
    with connect(url, max_size=None, proxy=None, open_timeout=30, close_timeout=5) as ws:
        codec.unpackb(ws.recv(timeout=30))
        try:
            ws.send(payload)
        except ConnectionClosed:  # refused from its header while we were still sending
            pass
        reply, code = None, None
        try:
            reply = ws.recv(timeout=30)
            ws.recv(timeout=30)
        except ConnectionClosed as e:
            code = e.rcvd.code if e.rcvd else None
        return (reply if isinstance(reply, str) else None), code


def cpu_s(pid):
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def status_mb(pid, field):
    text = open(f"/proc/{pid}/status").read()
    return int(re.search(rf"^{field}:\s+(\d+) kB", text, re.M).group(1)) / 1024


class GoodClient:
    """The GOOD_CLIENT process; ``count`` follows its progress lines."""

    def __init__(self, url):
        self.proc = subprocess.Popen([sys.executable, "-c", GOOD_CLIENT, url, str(PROGRESS_EVERY)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=cli_env(), cwd=REPO)
        assert self.proc.stdout.readline().strip() == "ready"
        self.count, self.samples = 0, None
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            if line.startswith("n "):
                self.count = int(line.split()[1])
            elif line.startswith("["):
                self.samples = json.loads(line)

    def stop(self):
        """Stop it; returns its samples [(time, round trip ms)]."""
        self.proc.stdin.write("stop\n")
        self.proc.stdin.close()
        self.reader.join(60)
        assert self.proc.wait(30) == 0 and self.samples is not None
        return self.samples


def p99_ms(samples, t0, t1):
    ms = np.array([m for t, m in samples if t0 <= t <= t1])
    return ms, float(np.percentile(ms, 99)) if len(ms) else float("inf")


def test_fuzzed_server_keeps_serving_a_good_client(tmp_path):
    rng = np.random.default_rng(13)
    small, huge = small_frames(rng), huge_frames()
    assert len(small) + len(huge) >= MIN_BAD_FRAMES
    log = open(tmp_path / "serve.log", "w")
    server = subprocess.Popen([*deva_cmd(), "serve", "--policy", "zero", "--mapping", "openpi_libero", "--port", "0"],
                              stdout=subprocess.PIPE, stderr=log, text=True, env=cli_env(), cwd=REPO)
    good, results, lock = None, [], threading.Lock()
    try:
        url = re.search(r"ws://[\d.]+:\d+", server.stdout.readline()).group(0)
        good = GoodClient(url)
        t_quiet = time.time()
        time.sleep(QUIET_S)  # the good client alone: the machine's own noise, for the report
        rss0, cpu0 = status_mb(server.pid, "VmRSS"), cpu_s(server.pid)
        deadline = time.monotonic() + MAX_FUZZ_S

        def fuzz(frames, huge_every=0):
            if sys.platform.startswith("linux"):  # the bad clients' own CPU is not the server's latency
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), FUZZ_NICE)
            hi, t0 = iter(huge), time.monotonic()
            for i, (name, payload) in enumerate(frames):
                if time.monotonic() > deadline:
                    return
                time.sleep(max(0.0, t0 + i * FUZZERS / FUZZ_RATE - time.monotonic()))
                batch = [(name, payload)] + ([next(hi, None)] if huge_every and i % huge_every == 0 else [])
                for item in filter(None, batch):
                    try:
                        reply, code = send_bad(url, item[1])
                    except Exception as e:  # noqa: BLE001 - reported as unanswered below
                        reply, code = None, f"client: {type(e).__name__}: {e}"
                    with lock:
                        results.append((item[0], reply, code))

        t_start, count0, passes = time.time(), good.count, 0
        # Fuzz until the good client has made enough requests (counted, not timed: a loaded machine
        # only makes this take longer). Both count reads lag by up to PROGRESS_EVERY, hence the margin.
        while passes == 0 or ((time.time() - t_start < MIN_FUZZ_S
                               or good.count - count0 < MIN_GOOD_REQUESTS + PROGRESS_EVERY)
                              and time.monotonic() < deadline):
            order = rng.permutation(len(small))
            parts = [[small[j] for j in order[k::FUZZERS]] for k in range(FUZZERS)]
            threads = [threading.Thread(target=fuzz, args=(p, len(p) // len(huge) if passes == 0 and k == 0 else 0))
                       for k, p in enumerate(parts)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            passes += 1
        t_end = time.time()
        hwm, rss1, cpu1 = status_mb(server.pid, "VmHWM"), status_mb(server.pid, "VmRSS"), cpu_s(server.pid)
        samples = good.stop()
    finally:
        for p in (good and good.proc, server):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(10)
        log.close()
    quiet, quiet_p99 = p99_ms(samples, t_quiet, t_start)
    lat, p99 = p99_ms(samples, t_start, t_end)
    print(f"\nfuzz: {len(results)} bad frames in {t_end - t_start:.1f} s ({passes} passes); good client: "
          f"{len(lat)} requests, median {np.median(lat):.2f} ms, p99 {p99:.2f} ms, max {lat.max():.1f} ms "
          f"(alone: {len(quiet)} requests, p99 {quiet_p99:.2f} ms); server RSS {rss0:.0f} MB -> peak "
          f"{hwm:.0f} MB (+{hwm - rss0:.0f}), after {rss1:.0f} MB; server CPU {cpu1 - cpu0:.1f} s; "
          f"load average {os.getloadavg()[0]:.1f}")
    assert len(results) >= MIN_BAD_FRAMES and len(lat) >= MIN_GOOD_REQUESTS, (len(results), len(lat))
    assert {name for name, _, _ in results} >= {name for name, _ in huge}
    unanswered = [(n, r, c) for n, r, c in results
                  if r is None or not r.startswith("deva-bench serve: ") or c not in ALLOWED_CLOSES]
    assert not unanswered, unanswered[:10]
    assert p99 < P99_LIMIT_MS and lat.max() < MAX_STALL_MS, (p99, lat.max())
    assert hwm - rss0 < RSS_LIMIT_MB, f"server RSS grew by {hwm - rss0:.0f} MB"
    errors = (tmp_path / "serve.log").read_text()
    assert "Traceback" not in errors and "handler failed" not in errors, errors[-3000:]
