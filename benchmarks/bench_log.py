"""Benchmark of the MCAP log's own cost: encoding + writing the 7 topics of one sample.

A script that prints figures (no asserts). One realistic sample (6 joints, 10 /tf frames,
2 coordinates, 5 multipliers, 9 desired values, 20 checks: the crank), written ``--samples``
times by:

- ``json + mcap``: compact JSON (the stdlib encoder) and the ``mcap`` package's Writer;
- ``orjson + mcap``: orjson and the ``mcap`` Writer;
- ``protobuf + mcap``: Foxglove's official protobuf classes (``foxglove-schemas-protobuf``)
  filled per sample, ``SerializeToString``, the ``mcap`` Writer (the other 5 topics as JSON);
- ``sdk objects``: the Foxglove SDK's own message objects (``foxglove.messages``), encoded
  natively and logged on SDK channels (the other 5 topics as JSON bytes);
- ``McapLogWriter``: hybridtask's writer (fixed-layout protobuf packing + the Foxglove SDK),
  input conversion and NaN checks included, one ``write_sample`` call a sample;
- ``write_block N``: the same writer given the samples N at a time as arrays (one row per
  sample, as the block compiler gives them), ``write_block`` calls.

Each figure is the best of ``--repeats`` runs, in µs per sample, finishing the file included.

Usage::

    python benchmarks/bench_log.py [--samples 5000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove
import foxglove.messages as fm
import numpy as np
import orjson
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from mcap.writer import CompressionType, Writer

from hybridtask.log import McapLogWriter

JOINTS = [f"joint{i}" for i in range(1, 7)]
FRAMES = [f"link{i}" for i in range(9)] + ["environment_contact"]
COORDS = ["s_K", "s_D"]
ACTIVE = ["f_t"]
REACTION = ["f_b", "f_c", "m_y0", "m_z0"]
DESIRED = ["s_K", "s_K_dot", "s_D", "s_D_dot", "f_t", "f_b", "f_c", "m_y0", "m_z0"]
CHECKS = [f"check_{i}" for i in range(19)] + ["constraint.pushing"]
TOPICS = ["/joint_states", "/tf", "/environment/state", "/contact/wrench", "/contact/lambda",
          "/task/desired", "/checks"]
NS = 1_000_000_000


def sample(i: int) -> dict[str, Any]:
    """The sample at t = i ms, as the compiler gives it (numpy arrays, lists for /tf)."""
    t = i / 1000
    c = np.arange(1.0, 7.0)
    return {
        "q": np.sin(c * t), "qdot": c * np.cos(c * t), "qddot": -c * c * np.sin(c * t),
        "u": 10.0 * np.cos(t + c),
        "frames": {name: ([0.1 * k, 0.2, t], [0.0, 0.0, math.sin(t / 2), math.cos(t / 2)],
                          "world") for k, name in enumerate(FRAMES)},
        "s": np.array([t, -t]), "sdot": np.array([1.0, -1.0]), "sddot": np.zeros(2),
        "wrench6": np.array([1.0, 2.0, 3.0 + t, 0.1, 0.2, 0.3]),
        "lambda_A": np.array([5.0]), "lambda_R": np.array([t, 0.0, 1e-13, -2e-14]),
        "desired": {n: t * k for k, n in enumerate(DESIRED)},
        "checks": {n: 1e-12 * i * k for k, n in enumerate(CHECKS)},
    }


def json_messages(ns: int, x: dict[str, Any]) -> list[dict[str, Any]]:
    """The 7 messages of the JSON layout (the log before the protobuf writer)."""
    sec, nsec = divmod(ns, NS)
    stamp = {"sec": sec, "nsec": nsec}
    q, qd, qdd, u = (x[k].tolist() for k in ("q", "qdot", "qddot", "u"))
    return [
        {"timestamp": stamp, "joints": [
            {"name": n, "position": a, "velocity": b, "acceleration": c, "effort": d}
            for n, a, b, c, d in zip(JOINTS, q, qd, qdd, u, strict=True)]},
        {"transforms": [
            {"timestamp": stamp, "parent_frame_id": par, "child_frame_id": ch,
             "translation": dict(zip("xyz", p, strict=True)),
             "rotation": dict(zip("xyzw", r, strict=True))}
            for ch, (p, r, par) in x["frames"].items()]},
        *rest_json(stamp, x),
    ]


def rest_json(stamp: dict[str, int], x: dict[str, Any]) -> list[dict[str, Any]]:
    """The 5 hybridtask.* messages of the JSON layout."""
    f = x["wrench6"].tolist()
    return [
        {"timestamp": stamp, "s": dict(zip(COORDS, x["s"].tolist(), strict=True)),
         "s_dot": dict(zip(COORDS, x["sdot"].tolist(), strict=True)),
         "s_ddot": dict(zip(COORDS, x["sddot"].tolist(), strict=True))},
        {"timestamp": stamp, "frame_id": "world",
         "wrench": {"force": dict(zip("xyz", f[:3], strict=True)),
                    "torque": dict(zip("xyz", f[3:], strict=True))}},
        {"timestamp": stamp, "active": dict(zip(ACTIVE, x["lambda_A"].tolist(), strict=True)),
         "reaction": dict(zip(REACTION, x["lambda_R"].tolist(), strict=True))},
        {"timestamp": stamp, "values": x["desired"]},
        {"timestamp": stamp, "values": x["checks"]},
    ]


def _mcap_writer(path: Path) -> tuple[Writer, list[int], Any]:
    f = path.open("wb")
    w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD, enable_crcs=True,
               enable_data_crcs=True)
    w.start(profile="", library="bench")
    schema = w.register_schema("x", "jsonschema", b"{}")
    return w, [w.register_channel(t, "json", schema) for t in TOPICS], f


def run_json_mcap(path: Path, samples: list[dict[str, Any]], n: int,
                  encode: Callable[[Any], bytes]) -> None:
    w, channels, f = _mcap_writer(path)
    for i in range(n):
        ns = i * 1_000_000
        for ch, msg in zip(channels, json_messages(ns, samples[i % len(samples)]), strict=True):
            w.add_message(ch, log_time=ns, data=encode(msg), publish_time=ns, sequence=i)
    w.finish()
    f.close()


_STDLIB = json.JSONEncoder(allow_nan=False, separators=(",", ":"), check_circular=False).encode


def run_protobuf_mcap(path: Path, samples: list[dict[str, Any]], n: int) -> None:
    w, channels, f = _mcap_writer(path)
    for i in range(n):
        ns = i * 1_000_000
        x = samples[i % len(samples)]
        sec, nsec = divmod(ns, NS)
        js = JointStates()
        js.timestamp.seconds, js.timestamp.nanos = sec, nsec
        for name, a, b, c, d in zip(JOINTS, x["q"].tolist(), x["qdot"].tolist(),
                                    x["qddot"].tolist(), x["u"].tolist(), strict=True):
            js.joints.add(name=name, position=a, velocity=b, acceleration=c, effort=d)
        tf = FrameTransforms()
        for child, (p, r, parent) in x["frames"].items():
            item = tf.transforms.add(parent_frame_id=parent, child_frame_id=child)
            item.timestamp.seconds, item.timestamp.nanos = sec, nsec
            item.translation.x, item.translation.y, item.translation.z = p
            item.rotation.x, item.rotation.y, item.rotation.z, item.rotation.w = r
        data = [js.SerializeToString(), tf.SerializeToString()] + [
            orjson.dumps(m) for m in rest_json({"sec": sec, "nsec": nsec}, x)]
        for ch, d in zip(channels, data, strict=True):
            w.add_message(ch, log_time=ns, data=d, publish_time=ns, sequence=i)
    w.finish()
    f.close()


def run_sdk_objects(path: Path, samples: list[dict[str, Any]], n: int) -> None:
    ctx = foxglove.Context()
    f = path.open("wb")
    w = foxglove.open_mcap(f, context=ctx, writer_options=MCAPWriteOptions(
        compression=MCAPCompression.Zstd, compression_threads=0))
    from foxglove.channels import FrameTransformsChannel, JointStatesChannel
    js_ch = JointStatesChannel("/joint_states", context=ctx)
    tf_ch = FrameTransformsChannel("/tf", context=ctx)
    rest = [foxglove.Channel(t, schema=foxglove.Schema(name="x", encoding="jsonschema",
                                                       data=b"{}"),
                             message_encoding="json", context=ctx) for t in TOPICS[2:]]
    for i in range(n):
        ns = i * 1_000_000
        x = samples[i % len(samples)]
        sec, nsec = divmod(ns, NS)
        stamp = fm.Timestamp(sec, nsec)
        js_ch.log(fm.JointStates(timestamp=stamp, joints=[
            fm.JointState(name=name, position=a, velocity=b, acceleration=c, effort=d)
            for name, a, b, c, d in zip(JOINTS, x["q"].tolist(), x["qdot"].tolist(),
                                        x["qddot"].tolist(), x["u"].tolist(), strict=True)]),
            log_time=ns)
        tf_ch.log(fm.FrameTransforms(transforms=[
            fm.FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child,
                              translation=fm.Vector3(x=p[0], y=p[1], z=p[2]),
                              rotation=fm.Quaternion(x=r[0], y=r[1], z=r[2], w=r[3]))
            for child, (p, r, parent) in x["frames"].items()]), log_time=ns)
        for ch, m in zip(rest, rest_json({"sec": sec, "nsec": nsec}, x), strict=True):
            ch.log(orjson.dumps(m), log_time=ns)
    w.close()
    f.close()


def run_writer(path: Path, samples: list[dict[str, Any]], n: int) -> None:
    with McapLogWriter(path, joint_names=JOINTS, coordinate_names=COORDS, active_names=ACTIVE,
                       reaction_names=REACTION, check_names=CHECKS,
                       desired_names=DESIRED) as w:
        for i in range(n):
            w.write_sample(i / 1000, **samples[i % len(samples)])
        w.close({})


def blocks(samples: list[dict[str, Any]], n: int) -> dict[str, np.ndarray]:
    """The ``write_block`` arrays of samples 0..n-1 (``samples`` repeated), one row each."""
    rows = [samples[i % len(samples)] for i in range(n)]
    out = {k: np.array([x[k] for x in rows]) for k in (
        "q", "qdot", "qddot", "u", "s", "sdot", "sddot", "wrench6", "lambda_A", "lambda_R")}
    out["frame_positions"] = np.array([[x["frames"][f][0] for f in FRAMES] for x in rows])
    out["frame_quaternions"] = np.array([[x["frames"][f][1] for f in FRAMES] for x in rows])
    out["desired"] = np.array([[x["desired"][d] for d in DESIRED] for x in rows])
    out["checks"] = np.array([[x["checks"][c] for c in CHECKS] for x in rows])
    return out


def run_blocks(path: Path, arrays: dict[str, np.ndarray], n: int, size: int) -> None:
    t = np.arange(n) / 1000
    with McapLogWriter(path, joint_names=JOINTS, coordinate_names=COORDS, active_names=ACTIVE,
                       reaction_names=REACTION, check_names=CHECKS, desired_names=DESIRED,
                       frame_names=FRAMES) as w:
        for first in range(0, n, size):
            rows = slice(first, first + size)
            w.write_block(t[rows], **{k: v[rows] for k, v in arrays.items()})
        w.close({})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    samples = [sample(i) for i in range(100)]
    n = args.samples
    arrays = blocks(samples, n)
    candidates: dict[str, Callable[[Path], None]] = {
        "json + mcap": lambda p: run_json_mcap(p, samples, n, lambda m: _STDLIB(m).encode()),
        "orjson + mcap": lambda p: run_json_mcap(p, samples, n, orjson.dumps),
        "protobuf + mcap": lambda p: run_protobuf_mcap(p, samples, n),
        "sdk objects": lambda p: run_sdk_objects(p, samples, n),
        "McapLogWriter": lambda p: run_writer(p, samples, n),
        **{f"write_block {size}": lambda p, size=size: run_blocks(p, arrays, n, size)
           for size in (64, 256)},
    }
    print(f"{n} samples (6 joints, {len(FRAMES)} frames, {len(COORDS)} coordinates, "
          f"{len(ACTIVE) + len(REACTION)} λ, {len(CHECKS)} checks) at 1 kHz; best of "
          f"{args.repeats}")
    print(f"{'candidate':<18} {'µs/sample':>10} {'bytes/sample':>13} {'bytes per task s':>17}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, run in candidates.items():
            best = math.inf
            path = Path(tmp) / f"{name.replace(' ', '_')}.mcap"
            for _ in range(args.repeats):
                path.unlink(missing_ok=True)
                start = time.perf_counter()
                run(path)
                best = min(best, time.perf_counter() - start)
            size = path.stat().st_size
            print(f"{name:<18} {best / n * 1e6:>10.1f} {size / n:>13.1f} "
                  f"{size / (n / 1000):>17,.0f}")


if __name__ == "__main__":
    main()
