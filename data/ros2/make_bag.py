#!/usr/bin/env python3
"""Write the first scans of the MIT CSAIL CARMEN log as a ROS 2 bag, with the independent
pure-Python library rosbags (no ROS installation, no CPS code).

    pip install rosbags==0.11.9
    python3 data/ros2/make_bag.py data/carmen/mit-csail-first200.clf.gz \
        data/carmen/csail-reference-poses-first200.txt data/ros2/mit-csail-first200-mcap mcap

Topics (one /scan, /odom and /tf message per FLASER line, all stamped with its
ipc_timestamp converted from its decimal text to integer nanoseconds exactly):

* /scan        sensor_msgs/msg/LaserScan  frame laser; angle_min = -pi/2, increment pi/360
               (361 beams over 180 deg, the CARMEN convention), range_min 0, range_max 81.90;
               ranges float32, the no-return code 81.91 m written as +inf (REP 117).
* /odom        nav_msgs/msg/Odometry      odom -> base_link, pose (odom_x, odom_y, 0) and
               yaw odom_theta; covariances zero (not in the log).
* /tf          tf2_msgs/msg/TFMessage     odom -> base_link, as /odom.
* /tf_static   tf2_msgs/msg/TFMessage     base_link -> laser, identity (the log's laser offset
               is 0), stamped with the first scan.
* /ground_truth geometry_msgs/msg/PoseStamped  frame map: the reference pose of a scan (the
               join table's rows), stamped with that scan's stamp.

The output folder must not exist. storage: mcap or sqlite3.
"""

import gzip
import math
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

NO_RETURN = 81.91


def stamp_ns(text: str) -> int:
    """Decimal seconds text -> integer nanoseconds, exactly."""
    sec, _, frac = text.partition(".")
    return int(sec) * 1_000_000_000 + int((frac + "000000000")[:9])


def read_flaser(path: Path):
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        for line in f:
            fields = line.split()
            if not fields or fields[0] != "FLASER":
                continue
            n = int(fields[1])
            ranges = [float(v) for v in fields[2 : 2 + n]]
            rest = fields[2 + n :]
            odom = tuple(float(v) for v in rest[3:6])
            yield ranges, odom, stamp_ns(rest[6])


def read_reference(path: Path):
    out = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        f = line.split()
        out[int(f[0])] = (stamp_ns(f[2]), float(f[3]), float(f[4]), float(f[5]))
    return out


def main() -> None:
    if len(sys.argv) != 5 or sys.argv[4] not in ("mcap", "sqlite3"):
        sys.exit(__doc__)
    log, reference, out, storage = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    LaserScan = T["sensor_msgs/msg/LaserScan"]
    Odometry = T["nav_msgs/msg/Odometry"]
    TFMessage = T["tf2_msgs/msg/TFMessage"]
    TransformStamped = T["geometry_msgs/msg/TransformStamped"]
    Transform = T["geometry_msgs/msg/Transform"]
    Vector3 = T["geometry_msgs/msg/Vector3"]
    Quaternion = T["geometry_msgs/msg/Quaternion"]
    Point = T["geometry_msgs/msg/Point"]
    Pose = T["geometry_msgs/msg/Pose"]
    PoseStamped = T["geometry_msgs/msg/PoseStamped"]
    PoseWithCovariance = T["geometry_msgs/msg/PoseWithCovariance"]
    Twist = T["geometry_msgs/msg/Twist"]
    TwistWithCovariance = T["geometry_msgs/msg/TwistWithCovariance"]

    def time(ns: int):
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def yaw_quaternion(theta: float):
        return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))

    scans = list(read_flaser(log))
    refs = read_reference(reference)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(out, version=8, storage_plugin=plugin) as w:
        c_static = w.add_connection("/tf_static", TFMessage.__msgtype__, typestore=ts)
        c_tf = w.add_connection("/tf", TFMessage.__msgtype__, typestore=ts)
        c_odom = w.add_connection("/odom", Odometry.__msgtype__, typestore=ts)
        c_scan = w.add_connection("/scan", LaserScan.__msgtype__, typestore=ts)
        c_truth = w.add_connection("/ground_truth", PoseStamped.__msgtype__, typestore=ts)
        first = scans[0][2]
        identity = Transform(translation=Vector3(x=0.0, y=0.0, z=0.0), rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
        static = TFMessage(transforms=[TransformStamped(header=Header(stamp=time(first), frame_id="base_link"), child_frame_id="laser", transform=identity)])
        w.write(c_static, first, ts.serialize_cdr(static, TFMessage.__msgtype__))
        zero36 = np.zeros(36, dtype=np.float64)
        inc = np.float32(math.pi / 360)
        amin = np.float32(-math.pi / 2)
        for k, (ranges, (ox, oy, oth), ns) in enumerate(scans):
            q = yaw_quaternion(oth)
            tf = TFMessage(transforms=[TransformStamped(header=Header(stamp=time(ns), frame_id="odom"), child_frame_id="base_link",
                                                        transform=Transform(translation=Vector3(x=ox, y=oy, z=0.0), rotation=q))])
            w.write(c_tf, ns, ts.serialize_cdr(tf, TFMessage.__msgtype__))
            odom = Odometry(header=Header(stamp=time(ns), frame_id="odom"), child_frame_id="base_link",
                            pose=PoseWithCovariance(pose=Pose(position=Point(x=ox, y=oy, z=0.0), orientation=q), covariance=zero36),
                            twist=TwistWithCovariance(twist=Twist(linear=Vector3(x=0.0, y=0.0, z=0.0), angular=Vector3(x=0.0, y=0.0, z=0.0)), covariance=zero36))
            w.write(c_odom, ns, ts.serialize_cdr(odom, Odometry.__msgtype__))
            r = np.array([math.inf if v == NO_RETURN else v for v in ranges], dtype=np.float32)
            scan = LaserScan(header=Header(stamp=time(ns), frame_id="laser"), angle_min=amin,
                             angle_max=np.float32(amin + np.float32(len(ranges) - 1) * inc), angle_increment=inc,
                             time_increment=np.float32(0.0), scan_time=np.float32(0.210025), range_min=np.float32(0.0),
                             range_max=np.float32(81.90), ranges=r, intensities=np.zeros(0, dtype=np.float32))
            w.write(c_scan, ns, ts.serialize_cdr(scan, LaserScan.__msgtype__))
            if k in refs:
                rns, x, y, th = refs[k]
                if rns != ns:
                    sys.exit(f"{reference}: scan {k}: ipc time {rns} ns, the log says {ns} ns")
                pose = PoseStamped(header=Header(stamp=time(ns), frame_id="map"),
                                   pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=yaw_quaternion(th)))
                w.write(c_truth, ns, ts.serialize_cdr(pose, PoseStamped.__msgtype__))


if __name__ == "__main__":
    main()
