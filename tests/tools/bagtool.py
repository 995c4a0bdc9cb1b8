"""Test-only tools, independent of tendonscope: write a ROS 2 bag (MCAP, CDR) from a
recording folder with the reference `mcap-ros2-support` writer, and summarise an MCAP
file with the reference `mcap` reader.

    bagtool.py write REC OUT --left mono8 --right jpeg [--right-offset-ms 0.3]
                   [--frames N] [--truncate-bytes N] [--twice]
    bagtool.py summary FILE        # JSON: per topic schema, encoding, count, first message
"""
import argparse
import csv
import io
import json
import sys
from pathlib import Path

from PIL import Image

TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
SEP = "=" * 80 + "\n"
IMAGE_DEF = ("std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
             "uint8 is_bigendian\nuint32 step\nuint8[] data\n" + SEP + HEADER + SEP + TIME)
COMPRESSED_DEF = "std_msgs/Header header\nstring format\nuint8[] data\n" + SEP + HEADER + SEP + TIME
STRING_DEF = "string data\n"


def image_message(path, kind, stamp_ns, frame_id):
    img = Image.open(path)
    header = {"stamp": {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9}, "frame_id": frame_id}
    if kind == "jpeg" and Path(path).suffix.lower() in (".jpg", ".jpeg"):
        # The file's own bytes: the same JPEG the folder holds.
        return "compressed", {"header": header, "format": "jpeg", "data": Path(path).read_bytes()}
    if kind in ("jpeg", "png"):
        buf = io.BytesIO()
        img.convert("L").save(buf, format="JPEG" if kind == "jpeg" else "PNG", quality=95)
        return "compressed", {"header": header, "format": kind, "data": buf.getvalue()}
    grey = img.convert("L")
    w, h = grey.size
    if kind == "mono8":
        data, step = grey.tobytes(), w
    elif kind == "mono16":
        data = b"".join(bytes([v, v]) for v in grey.tobytes())  # little endian, v * 257
        step = 2 * w
    elif kind in ("rgb8", "bgr8"):
        data, step = grey.convert("RGB").tobytes(), 3 * w
    else:  # an encoding tendonscope does not read, e.g. yuv422
        data, step = grey.tobytes() * 2, 2 * w
    return "raw", {"header": header, "height": h, "width": w, "encoding": kind,
                   "is_bigendian": 0, "step": step, "data": data}


def write(args):
    from mcap_ros2.writer import Writer
    rec = Path(args.rec)
    with open(rec / "timestamps.csv") as f:
        times = [float(r["time_s"]) for r in csv.DictReader(f)]
    lefts = sorted((rec / "left").iterdir())
    rights = sorted((rec / "right").iterdir())
    n = min(len(lefts), len(rights), len(times), args.frames or 10**9)
    start_ns = 1_700_000_000 * 10**9
    with open(args.out, "wb") as f:
        w = Writer(f)
        schemas = {"raw": w.register_msgdef("sensor_msgs/msg/Image", IMAGE_DEF),
                   "compressed": w.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED_DEF)}
        note = w.register_msgdef("std_msgs/msg/String", STRING_DEF)
        w.write_message(topic="/notes", schema=note, message={"data": "test bag"}, log_time=start_ns, publish_time=start_ns)
        # --twice: the recording as raw mono8 and as its JPEGs, on four topics.
        sides = [("left", lefts, args.left, 0.0), ("right", rights, args.right, args.right_offset_ms)]
        if args.twice:
            sides = [(s, f, k, 0.0) for s, f in (("left", lefts), ("right", rights)) for k in ("mono8", "jpeg")]
        for i in range(n):
            t_ns = start_ns + round(times[i] * 1e9)
            for side, files, kind, offset in sides:
                path = files[i]
                stamp = t_ns + round(offset * 1e6)
                topic = f"/stereo/{side}/image_raw" + ("/compressed" if kind in ("jpeg", "png") else "")
                which, msg = image_message(path, kind, stamp, f"camera_{side}")
                w.write_message(topic=topic, schema=schemas[which], message=msg, log_time=stamp, publish_time=stamp, sequence=i)
        w.finish()
    if args.truncate_bytes:
        data = Path(args.out).read_bytes()
        Path(args.out).write_bytes(data[: args.truncate_bytes])


def summary(args):
    from mcap.reader import make_reader
    out = {}
    with open(args.file, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            t = out.setdefault(channel.topic, {"schema": schema.name if schema else "", "encoding": channel.message_encoding, "count": 0})
            if t["count"] == 0 and channel.message_encoding == "json":
                t["first"] = json.loads(message.data)
            t["count"] += 1
    json.dump(out, sys.stdout)


p = argparse.ArgumentParser()
sub = p.add_subparsers(dest="cmd", required=True)
wp = sub.add_parser("write")
wp.add_argument("rec")
wp.add_argument("out")
wp.add_argument("--left", default="mono8")
wp.add_argument("--right", default="jpeg")
wp.add_argument("--right-offset-ms", type=float, default=0.0)
wp.add_argument("--frames", type=int, default=0)
wp.add_argument("--truncate-bytes", type=int, default=0)
wp.add_argument("--twice", action="store_true")
sp = sub.add_parser("summary")
sp.add_argument("file")
a = p.parse_args()
write(a) if a.cmd == "write" else summary(a)
