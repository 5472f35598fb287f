"""An independent ROS 2 peer for asn's tests, on Cyclone DDS (the middleware of rmw_cyclonedds_cpp).

It declares the ROS 2 types under their DDS names and speaks the DDS topics a ROS 2 node puts on the
wire (`/scan` is `rt/scan`). Two roles:

  robot  plays a real robot in a rectangular room: publishes LaserScan on rt/scan and
         PoseWithCovarianceStamped on rt/amcl_pose at --rate Hz, integrates the Twists it reads on
         rt/cmd_vel into that pose (the loop is closed), and can stop or kill the robot's node.
         It can also flood rt/scan with oversized scans from a second writer (--flood-mb,
         --flood-hz), send a forged DATAFRAG that announces a 4 GiB sample (--forge-datafrag-at),
         and watches the robot's driver's peak memory (VmHWM) meanwhile.
  watch  reads rt/<robot>/scan and rt/<robot>/amcl_pose of the robots named, as rviz would.

Either starts the asn command after `--` itself (in this network namespace) and prints one JSON
line of what it saw when that command ends.
"""

import argparse
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import dataclass, field

from cyclonedds._clayer import ddspy_write
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int8, int32, sequence, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader, InvalidSample
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header = field(default_factory=Header)
    angle_min: float32 = 0.0
    angle_max: float32 = 0.0
    angle_increment: float32 = 0.0
    time_increment: float32 = 0.0
    scan_time: float32 = 0.0
    range_min: float32 = 0.0
    range_max: float32 = 0.0
    ranges: sequence[float32] = field(default_factory=list)
    intensities: sequence[float32] = field(default_factory=list)


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class PoseWithCovarianceStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"):
    header: Header = field(default_factory=Header)
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped] = field(default_factory=list)


@dataclass
class Clock(IdlStruct, typename="rosgraph_msgs::msg::dds_::Clock_"):
    clock: Time = field(default_factory=Time)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time = field(default_factory=Time)
    resolution: float32 = 0.0
    width: uint32 = 0
    height: uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: sequence[int8] = field(default_factory=list)


# ROS 2 messages on the wire are XCDR1, as rmw_cyclonedds_cpp writes them.
XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
SENSOR = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), XCDR1)
RELIABLE = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(10), XCDR1)
# As tf2 and RViz read /map and /tf_static: what was published before they came is still theirs.
LATCHED = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(1),
              Policy.Durability.TransientLocal, XCDR1)


RADIUS = 0.25  # the robot's, as the scenario's platform has it


def valid(samples):
    """The samples that carry data (a writer going away yields an invalid one)."""
    return [s for s in samples if not isinstance(s, InvalidSample)]


def stamp(t):
    return Time(sec=int(t), nanosec=int((t - int(t)) * 1e9))


def room_scan(x, y, th, room, beams, fov, rmax):
    """Ranges from (x, y) facing th to the walls of the box room = (x0, y0, x1, y1)."""
    x0, y0, x1, y1 = room
    out = []
    for i in range(beams):
        a = th - fov / 2 + i * fov / (beams - 1)
        dx, dy = math.cos(a), math.sin(a)
        best = math.inf
        for t in ((x0 - x) / dx if dx < -1e-9 else math.inf, (x1 - x) / dx if dx > 1e-9 else math.inf,
                  (y0 - y) / dy if dy < -1e-9 else math.inf, (y1 - y) / dy if dy > 1e-9 else math.inf):
            best = min(best, t)
        out.append(best if best <= rmax else math.inf)
    return out


def pids_of(role_args):
    """Processes whose argv holds every one of role_args (the node of this run, say)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        if all(r in words for r in role_args):
            found.append(int(pid))
    return found


def vm_kb(pid, key):
    """A `key:  N kB` line of /proc/<pid>/status, or None once the process is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return None


def serialized(writer, sample):
    """The bytes DataWriter.write would send for sample, made once: a 16 MB scan takes Python a
    quarter of a second to serialize, too slow to send five a second."""
    ser = sample.serialize(use_version_2=writer._use_version_2)
    return ser.ljust((len(ser) + 3) & ~3, b"\0")


def forged_datafrag():
    """One RTPS message: a DATAFRAG to any reader (ENTITYID_UNKNOWN) from the SPDP writer, whose
    sample size is 0xFFFFFFFF. Every participant's SPDP reader takes it from anyone, so a reader that
    allocates what the first fragment announces asks for 4 GiB."""
    frag = bytes(1024)
    body = struct.pack("<HH4s4siIIHHI", 0, 28, bytes(4), bytes([0, 1, 0, 0xC2]), 0, 1, 1, 1, len(frag), 0xFFFFFFFF)
    body += frag
    header = b"RTPS" + bytes([2, 3, 0, 0]) + os.urandom(12)
    return header + struct.pack("<BBH", 0x16, 0x01, len(body)) + body


def send_forged(domain):
    """The forged DATAFRAG to SPDP's multicast group and to the discovery unicast ports of the
    first participants on this host (RTPS's port formula), each three times: UDP may drop one."""
    msg = forged_datafrag()
    base = 7400 + 250 * domain
    dests = [("239.255.0.1", base)] + [("127.0.0.1", base + 10 + 2 * p) for p in range(6)]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        for _ in range(3):
            for d in dests:
                s.sendto(msg, d)
            time.sleep(0.05)
    return len(dests)


def robot(args, dp, asn):
    scan_t = Topic(dp, "rt/scan", LaserScan)
    scan_w = DataWriter(dp, scan_t, qos=SENSOR)
    flood = None
    if args.flood_mb > 0:
        # Another writer on the scan topic (a second device, say), its scans far over any laser's.
        flood_w = DataWriter(dp, scan_t, qos=SENSOR)
        floats = int(args.flood_mb * 1024 * 1024) // 4
        flood = (flood_w, serialized(flood_w, LaserScan(
            header=Header(frame_id=args.laser_frame), angle_increment=1e-6, range_max=30.0,
            ranges=[1.0] * floats)))
    flooded = {"sent": 0, "bytes": len(flood[1]) if flood else 0}
    next_flood = time.monotonic() + 1.0
    driver_args = ["driver", "ros2", "--name", args.robot, "--out", args.out]
    driver = {"pid": None, "hwm_kb": 0, "rss_kb": 0}
    pose_w = DataWriter(dp, Topic(dp, "rt/amcl_pose", PoseWithCovarianceStamped), qos=SENSOR)
    # The laser's mounting on the base, as a robot's robot_state_publisher gives it on /tf_static.
    mx, my, myaw = args.tf_static if args.tf_static else (0.0, 0.0, 0.0)
    if args.tf_static:
        tf_static_w = DataWriter(dp, Topic(dp, "rt/tf_static", TFMessage), qos=LATCHED)
        tf_static_w.write(TFMessage(transforms=[TransformStamped(
            header=Header(stamp=stamp(time.time()), frame_id="base_link"), child_frame_id=args.laser_frame,
            transform=Transform(translation=Vector3(x=mx, y=my),
                                rotation=Quaternion(z=math.sin(myaw / 2), w=math.cos(myaw / 2))))]))
    cmd_r = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist), qos=RELIABLE)
    x, y, th = args.start
    room = tuple(args.room)
    fov, beams = math.pi, args.beams
    twists, events = [], {}
    v = w = 0.0
    period = 1.0 / args.rate
    next_t = time.monotonic()
    t0 = time.monotonic()
    node_args = ["node", "--name", args.robot, "--out", args.out]
    while asn.poll() is None:
        now = time.monotonic()
        if driver["pid"] is None:
            driver["pid"] = next(iter(pids_of(driver_args)), None)
        if driver["pid"] is not None:
            driver["hwm_kb"] = max(driver["hwm_kb"], vm_kb(driver["pid"], "VmHWM") or 0)
            driver["rss_kb"] = max(driver["rss_kb"], vm_kb(driver["pid"], "VmRSS") or 0)
        while flood and now >= next_flood:
            if ddspy_write(flood[0]._ref, flood[1]) >= 0:
                flooded["sent"] += 1
            next_flood += 1.0 / args.flood_hz
        for s in valid(cmd_r.take(N=100)):
            v, w = s.linear.x, s.angular.z
            twists.append([now - t0, v, w])
        # The base follows its last command, as a diff-drive controller does, and stops at a wall
        # (its bumper): it turns on the spot until the node steers it free.
        nx, ny = x + v * period * math.cos(th), y + v * period * math.sin(th)
        x0, y0, x1, y1 = room
        if x0 + RADIUS <= nx <= x1 - RADIUS and y0 + RADIUS <= ny <= y1 - RADIUS:
            x, y = nx, ny
        th += w * period
        wall = time.time()
        t = now - t0
        muted = args.mute_sensors_at is not None and args.mute_sensors_at <= t < args.unmute_sensors_at
        if muted:
            events.setdefault("mute", [t, 1])
        elif "mute" in events:
            events.setdefault("unmute", [t, 1])
        if not muted:
            scan_w.write(LaserScan(
                header=Header(stamp=stamp(wall), frame_id=args.laser_frame),
                angle_min=-fov / 2, angle_max=fov / 2, angle_increment=fov / (beams - 1),
                scan_time=period, range_min=0.05, range_max=30.0,
                ranges=room_scan(x + mx * math.cos(th) - my * math.sin(th), y + mx * math.sin(th) + my * math.cos(th),
                                 th + myaw, room, beams, fov, 30.0)))
            pose_w.write(PoseWithCovarianceStamped(
                header=Header(stamp=stamp(wall), frame_id="map"),
                pose=PoseWithCovariance(pose=Pose(
                    position=Point(x=x, y=y),
                    orientation=Quaternion(z=math.sin(th / 2), w=math.cos(th / 2))))))
        if args.forge_datafrag_at is not None and t >= args.forge_datafrag_at and "forge" not in events:
            events["forge"] = [t, send_forged(args.domain)]
        for name, at, sig in (("stop", args.stop_node_at, signal.SIGSTOP),
                              ("cont", args.cont_node_at, signal.SIGCONT),
                              ("kill", args.kill_node_at, signal.SIGKILL)):
            if at is not None and t >= at and name not in events:
                pids = pids_of(node_args)
                for pid in pids:
                    os.kill(pid, sig)
                events[name] = [t, len(pids)]
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    seen = {"twists": twists, "events": events, "end_pose": [x, y, th]}
    if flood or args.forge_datafrag_at is not None:
        seen["flood"] = flooded
        seen["driver"] = {"pid": driver["pid"], "hwm_mb": driver["hwm_kb"] / 1024,
                          "rss_mb": driver["rss_kb"] / 1024}
    return seen


def watch(args, dp, asn):
    readers = {}
    for r in args.robots:
        readers[r] = (DataReader(dp, Topic(dp, f"rt/{r}/scan", LaserScan), qos=SENSOR),
                      DataReader(dp, Topic(dp, f"rt/{r}/amcl_pose", PoseWithCovarianceStamped), qos=SENSOR))
    seen = {r: {"scans": [], "poses": [], "beams": 0, "scan_frame": "", "pose_frame": ""} for r in args.robots}
    tf_r = DataReader(dp, Topic(dp, "rt/tf", TFMessage), qos=RELIABLE)
    est_r = {r: DataReader(dp, Topic(dp, f"rt/{r}/estimate", OccupancyGrid), qos=LATCHED) for r in args.robots}
    estimates = {r: {"count": 0} for r in args.robots}
    clock_r = DataReader(dp, Topic(dp, "rt/clock", Clock), qos=SENSOR)
    # The latched topics are read by readers made late, after asn has published them.
    latched = None
    tf, tf_static, clocks, grid = {}, {}, [], None
    t0 = time.monotonic()
    while asn.poll() is None:
        t = time.monotonic() - t0
        if latched is None and t >= args.late:
            latched = (DataReader(dp, Topic(dp, "rt/tf_static", TFMessage), qos=LATCHED),
                       DataReader(dp, Topic(dp, "rt/map", OccupancyGrid), qos=LATCHED))
        for m in valid(tf_r.take(N=100)):
            for x in m.transforms:
                tr = x.transform.translation
                tf.setdefault(f"{x.header.frame_id} {x.child_frame_id}", []).append([t, tr.x, tr.y])
        for r, er in est_r.items():
            for g in valid(er.take(N=10)):
                i = g.info
                estimates[r] = {"count": estimates[r]["count"] + 1, "frame": g.header.frame_id, "width": i.width,
                                "height": i.height, "resolution": i.resolution, "len": len(g.data),
                                "max": max(g.data), "min": min(g.data), "nonzero": sum(1 for v in g.data if v > 0)}
        for c in valid(clock_r.take(N=100)):
            clocks.append(c.clock.sec + c.clock.nanosec * 1e-9)
        if latched is not None:
            for m in valid(latched[0].take(N=100)):
                for x in m.transforms:
                    tr = x.transform.translation
                    tf_static[f"{x.header.frame_id} {x.child_frame_id}"] = [tr.x, tr.y, tr.z, x.transform.rotation.w]
            for g in valid(latched[1].take(N=10)):
                i = g.info
                grid = {"frame": g.header.frame_id, "width": i.width, "height": i.height,
                        "resolution": i.resolution, "origin": [i.origin.position.x, i.origin.position.y],
                        "len": len(g.data), "unknown": sum(1 for v in g.data if v == -1),
                        "free": sum(1 for v in g.data if v == 0), "occupied": sum(1 for v in g.data if v == 100),
                        "first_row": list(g.data[:i.width])}
        for r, (sr, pr) in readers.items():
            for s in valid(sr.take(N=100)):
                seen[r]["scans"].append(t)
                seen[r]["beams"] = len(s.ranges)
                seen[r]["scan_frame"] = s.header.frame_id
            for p in valid(pr.take(N=100)):
                seen[r]["poses"].append(t)
                seen[r]["pose_frame"] = p.header.frame_id
        time.sleep(0.01)
    return {"robots": seen, "tf": tf, "tf_static": tf_static, "clock": clocks, "map": grid, "estimates": estimates}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("role", choices=["robot", "watch"])
    p.add_argument("--robot", default="", help="robot: the node's name in the scenario")
    p.add_argument("--out", default="", help="robot: the run's folder (finds its node)")
    p.add_argument("--start", type=float, nargs=3, default=[0.0, 0.0, 0.0])
    p.add_argument("--room", type=float, nargs=4, default=[-2.0, -2.0, 2.0, 2.0])
    p.add_argument("--beams", type=int, default=241)
    p.add_argument("--rate", type=float, default=10.0)
    p.add_argument("--laser-frame", default="base_scan")
    p.add_argument("--tf-static", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                   help="robot: publish the laser's mounting (base_link -> laser frame) on /tf_static")
    p.add_argument("--stop-node-at", type=float)
    p.add_argument("--cont-node-at", type=float)
    p.add_argument("--kill-node-at", type=float)
    p.add_argument("--mute-sensors-at", type=float, help="robot: stop publishing scan and pose then")
    p.add_argument("--unmute-sensors-at", type=float, default=math.inf)
    p.add_argument("--flood-mb", type=float, default=0.0,
                   help="robot: also publish scans of this many MB on rt/scan, from a second writer")
    p.add_argument("--flood-hz", type=float, default=5.0)
    p.add_argument("--forge-datafrag-at", type=float,
                   help="robot: send a forged DATAFRAG announcing a 4 GiB sample then")
    p.add_argument("--robots", nargs="*", default=[], help="watch: the robots' ROS names")
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--late", type=float, default=3.0, help="watch: when to start reading /map and /tf_static")
    argv = sys.argv[1:]
    cut = argv.index("--") if "--" in argv else len(argv)
    args, cmd = p.parse_args(argv[:cut]), argv[cut + 1:]
    if not cmd:
        p.error("give the asn command to run after --")
    dp = DomainParticipant(args.domain)
    # A SIGTERM (a test giving up) ends the asn command too, through the `finally` below.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    asn = subprocess.Popen(cmd)
    try:
        seen = robot(args, dp, asn) if args.role == "robot" else watch(args, dp, asn)
    finally:
        if asn.poll() is None:
            asn.terminate()
        code = asn.wait()
    seen["asn_exit"] = code
    print(json.dumps(seen), flush=True)


if __name__ == "__main__":
    sys.exit(main())
