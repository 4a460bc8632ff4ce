"""The recorder against 1 and 4 robots on one router: rows of `telerobot bench --only scaling`.

docs/ARCHITECTURE.md, Recording. A real ``telerobot router`` on a private loopback port;
per robot a publisher process sends that robot's topics at the nodes' default rates
(:data:`ROBOT_RATES_HZ`, messages as full as the nodes send them, through the nodes' own
publishers: the same QoS per topic) as a Zenoh client of the router, and one
``telerobot record --robot <name>`` process per robot records them, as users run it.

One recorder per robot, not one for all: a recording is one robot's session (channel
topics relative to ``telerobot/<robot>/``, the robot in its metadata, one scenario's
config), which is what ``info``, ``report``, ``replay`` and ``repair`` read; per robot
the recorders also use every core and a burst on one robot cannot delay another's file.

Figures per row: the offered and recorded message rates, messages lost (published minus
recorded: superpixels and world/state may be dropped by Zenoh under congestion, by their
QoS), the recorders' CPU (each, mean, and all) and the router's while the stream ran
[% of one core], and the recording lag (log time, stamped on arrival, minus the publish
stamp) p50/p99 [ms].
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

ROBOT_RATES_HZ: dict[str, float] = {  # one robot's session at the scenario defaults
    "slave/state": 1000.0,
    "master/command": 100.0,
    "perception/collision": 30.0,
    "perception/superpixels": 30.0,
    "world/state": 60.0,
    "slave/learning": 10.0,
    "master/heartbeat": 2.0,
    "slave/heartbeat": 2.0,
    "perception/heartbeat": 2.0,
}
SCALING_ROBOTS = (1, 4)
STREAM_S = 10.0  # [s] each row's stream


def session_messages(seed: int = 0) -> dict:
    """One message per topic of :data:`ROBOT_RATES_HZ`, as full as the nodes send them
    (the demo's sizes: slave/state ~850 B, superpixels of 160 segments ~5 kB)."""
    from common.messages import (
        ArmCollision,
        CollisionInfo,
        Heartbeat,
        Learning,
        MasterCommand,
        Obstacle,
        SlaveState,
        Superpixels,
        WorldState,
    )

    rng = np.random.default_rng(seed)
    v = lambda n=7, s=1.0: rng.uniform(-s, s, n)  # noqa: E731
    arm = ArmCollision(
        p_cr=v(3), p_co=v(3), d=0.3, links_above=4, obstacle=True, link_d=np.abs(v()), link_p_co=v(21).reshape(7, 3)
    )
    n_sp = 160
    msgs = {
        "slave/state": SlaveState(
            t=1.0,
            q=v(),
            dq=v(),
            tau=v(7, 50),
            q_d=v(),
            dq_d=v(),
            e_theta=v(7, 0.01),
            rho=np.abs(v()),
            q_p=v(),
            x_e=v(3),
            x_d=v(3),
            alpha=0.3,
            d=0.25,
            cmd_seq=1,
            collision_seq=1,
            rho_paper=np.abs(v()),
        ),  # fmt: skip
        "master/command": MasterCommand(x_m=v(3), x_d=v(3), xdot_d=v(3)),
        "perception/collision": CollisionInfo(frame_stamp_ns=1, arms={"right": arm, "left": arm}),
        "perception/superpixels": Superpixels(
            frame_stamp_ns=1,
            centroids=v(3 * n_sp).reshape(n_sp, 3),
            sizes=rng.integers(1, 400, n_sp),
            labels=rng.integers(0, 3, n_sp),
        ),
        "world/state": WorldState(
            t=1.0, q_right=v(), q_left=v(), obstacles=(Obstacle(size=np.array([0.05, 0, 0]), pos=v(3)),)
        ),
        "slave/learning": Learning(t=1.0, tau_nn=v(), w_g_col_norms=np.abs(v()), w_norms=np.abs(v(4))),
    }
    for node in ("master", "slave", "perception"):
        msgs[f"{node}/heartbeat"] = Heartbeat(node=node, pid=os.getpid(), version="0.1.0")
    return msgs


def publish_session(endpoint: str, robot: str, seconds: float) -> dict:
    """Publish one robot's session for ``seconds`` through the router at ``endpoint``
    (every topic at its rate, stamped by the nodes' publishers); what was sent per topic."""
    from common.netconfig import NetConfig
    from common.zenoh_bus import open_bus

    msgs = session_messages()
    with open_bus(NetConfig(mode="client", robot=robot, connect=(endpoint,))) as bus:
        pubs = {t: bus.publisher(t) for t in ROBOT_RATES_HZ}
        for t in ROBOT_RATES_HZ:  # the recorder is subscribed through the router: nothing sent is unheard
            if not bus.wait_for_subscribers(t, 30.0):
                raise SystemExit(f"no subscriber for {t} of robot {robot} within 30 s")
        print("streaming", flush=True)  # the parent measures CPU from here
        period = {t: 1.0 / hz for t, hz in ROBOT_RATES_HZ.items()}
        t0 = time.monotonic()
        due = dict.fromkeys(ROBOT_RATES_HZ, t0)
        sent = dict.fromkeys(ROBOT_RATES_HZ, 0)
        end = t0 + seconds
        while (now := time.monotonic()) < end:
            for t, d in due.items():
                while d <= now:  # behind (a loaded host): catch up, the rate is what is offered
                    pubs[t].publish(msgs[t])
                    sent[t] += 1
                    d += period[t]
                due[t] = d
            time.sleep(max(0.0, min(due.values()) - time.monotonic()))
        elapsed = time.monotonic() - t0
        time.sleep(0.5)  # the last messages leave before the session closes
    return {"robot": robot, "sent": sent, "seconds": elapsed}


def _cpu_s(pid: int) -> float:
    """[s] user + system CPU of process ``pid`` so far (Linux; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def scaling_row(n_robots: int, seconds: float = STREAM_S) -> dict:
    """One row: ``n_robots`` robots' sessions through one router, one recorder per robot."""
    from common.recording import read_recording
    from common.waiting import free_port, stop_process, wait_until
    from common.zenoh_bus import DROPPABLE_TOPICS

    py = sys.executable
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    tag = f"scale{os.getpid()}"
    robots = [f"{tag}r{i}" for i in range(n_robots)]
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory() as tmp:
        try:
            router = subprocess.Popen(
                [py, "-m", "telerobot", "router", "--listen", ep],
                stdout=subprocess.DEVNULL,
                stderr=open(os.path.join(tmp, "router.log"), "wb"),
            )
            procs.append(router)
            wait_until(lambda: _listening(port), 30, "the router", [router])
            recorders, files = [], []
            for r in robots:
                out = os.path.join(tmp, f"{r}.mcap")
                rec = subprocess.Popen(
                    [py, "-m", "telerobot", "record", "--out", out, "--mode", "client", "--connect", ep, "--robot", r],
                    stdout=subprocess.DEVNULL,
                    stderr=open(os.path.join(tmp, f"{r}.log"), "wb"),
                )
                procs.append(rec)
                recorders.append(rec)
                files.append(out)
            for rec, out in zip(recorders, files, strict=True):
                wait_until(functools.partial(os.path.exists, out), 60, "the recorder's file", [rec])
            pub_logs = [os.path.join(tmp, f"{r}.pub.log") for r in robots]
            pubs = [
                subprocess.Popen(
                    [py, "-m", "telerobot.analysis.record_scaling", "--publish", ep, r, str(seconds)],
                    stdout=subprocess.PIPE,
                    stderr=open(log, "wb"),
                    text=True,
                )
                for r, log in zip(robots, pub_logs, strict=True)
            ]
            procs.extend(pubs)
            for p, log in zip(pubs, pub_logs, strict=True):  # every publisher has found its recorder and streams
                if p.stdout is None or p.stdout.readline().strip() != "streaming":
                    raise RuntimeError(f"scaling publisher failed: {_tail(p, log)}")
            cpu0 = {p.pid: _cpu_s(p.pid) for p in [router, *recorders]}
            t0 = time.monotonic()
            outs = [p.communicate(timeout=seconds + 120)[0] for p in pubs]
            wall = time.monotonic() - t0 - 0.5  # less the publishers' closing pause
            cpu1 = {p.pid: _cpu_s(p.pid) for p in [router, *recorders]}
            for p, log in zip(pubs, pub_logs, strict=True):
                if p.returncode != 0:
                    raise RuntimeError(f"scaling publisher failed: {_tail(p, log)}")
            sent = [json.loads(o.strip().splitlines()[-1]) for o in outs]
            for rec, r in zip(recorders, robots, strict=True):
                stop_process(rec, signal.SIGINT, log_path=os.path.join(tmp, f"{r}.log"))
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait(10)
        n_sent = sum(sum(s["sent"].values()) for s in sent)
        stream_s = max(s["seconds"] for s in sent)
        n_rec = lost_kept = 0
        lags: list[float] = []
        for out, s in zip(files, sent, strict=True):
            recording = read_recording(out)
            n_rec += sum(recording.counts[t] for t in ROBOT_RATES_HZ)
            lost_kept += sum(n - recording.counts[t] for t, n in s["sent"].items() if t not in DROPPABLE_TOPICS)
            lags.extend((log - pub) / 1e6 for _, log, pub, _ in recording.raw(list(ROBOT_RATES_HZ)))
    rec_cpu = [(cpu1[p.pid] - cpu0[p.pid]) / wall * 100 for p in recorders]
    return {
        "component": "recorder",
        "robots": n_robots,
        "recorders": n_robots,  # one per robot (see the module doc)
        "offered_msgs_per_s": n_sent / stream_s,
        "recorded_msgs_per_s": n_rec / stream_s,
        "lost": n_sent - n_rec,
        "lost_kept_topics": lost_kept,  # of the topics Zenoh never drops (reliable, blocking)
        "stream_s": stream_s,
        "recorder_cpu_pct_each": float(np.mean(rec_cpu)),  # [% of a core] mean over the recorders
        "recorder_cpu_pct_total": float(np.sum(rec_cpu)),
        "router_cpu_pct": (cpu1[router.pid] - cpu0[router.pid]) / wall * 100,
        "record_lag_p50_ms": float(np.percentile(lags, 50)) if lags else float("nan"),
        "record_lag_p99_ms": float(np.percentile(lags, 99)) if lags else float("nan"),
    }


def _tail(p: subprocess.Popen, log: str) -> str:
    p.wait(30)
    with open(log, errors="replace") as f:
        return f.read()[-1500:]


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def scaling() -> list[dict]:
    return [scaling_row(n) for n in SCALING_ROBOTS]


if __name__ == "__main__":  # a robot's publisher process
    if len(sys.argv) == 5 and sys.argv[1] == "--publish":
        print(json.dumps(publish_session(sys.argv[2], sys.argv[3], float(sys.argv[4]))), flush=True)
        sys.exit(0)
    sys.exit("usage: python -m telerobot.analysis.record_scaling --publish ENDPOINT ROBOT SECONDS")
