#!/usr/bin/env python3
"""A ROS 2 peer that is not ours, for the bridge's interoperability test: Eclipse Cyclone
DDS's Python binding (`pip install cyclonedds`), speaking ROS 2's wire names and types
without a ROS installation.

It plays the robot and the person. The robot: a 7-joint arm that integrates the joint
velocities it receives on rt/velocity_controller/commands (q += v dt, every 20 ms) and
publishes its sensor_msgs/JointState on rt/joint_states. The person: sensor_msgs/Joy on
rt/joy every 20 ms, following a script of phases. It records every command and status it
receives and every state it publishes, with the time since its start, and writes them as
JSON at the end. The checks are the Rust test's.

Run it only inside a network namespace of its own (DDS discovery multicasts):
    unshare -n sh -c 'ip link set lo up; ip link set lo multicast on;
                      ip route add 224.0.0.0/4 dev lo; python3 ros2_peer.py ...'

Usage: ros2_peer.py --script phases.json --joints a,b,... --start q1,q2,... --out log.json
                   [--stop-pid PID --stop-at SECONDS]   (SIGTERM to the bridge then)
where phases.json is a list of {"until": seconds, "axes": [x, y] or null (send no Joy),
"buttons": [...]}; the peer stops after the last phase.
"""

import argparse
import json
import os
import signal
import time
from dataclasses import dataclass, field

import cyclonedds.idl.types as t
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import cdrv0
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

# ROS 2's types as rosidl generates them for DDS: `pkg::msg::dds_::Name_`, fields in the
# .msg order, plain CDR (XCDR1, which is what ROS 2's RMWs and RustDDS use).


@cdrv0
@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@cdrv0
@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@cdrv0
@dataclass
class Joy(IdlStruct, typename="sensor_msgs::msg::dds_::Joy_"):
    header: Header = field(default_factory=Header)
    axes: t.sequence[t.float32] = field(default_factory=list)
    buttons: t.sequence[t.int32] = field(default_factory=list)


@cdrv0
@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@cdrv0
@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str = ""
    size: t.uint32 = 0
    stride: t.uint32 = 0


@cdrv0
@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: t.sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: t.uint32 = 0


@cdrv0
@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: t.sequence[t.float64] = field(default_factory=list)


@cdrv0
@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@cdrv0
@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: t.byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: t.sequence[KeyValue] = field(default_factory=list)


@cdrv0
@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


# ROS 2's default profile: reliable, volatile, keep-last 10; XCDR1 only.
QOS = Qos(
    Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)


def stamp():
    ns = time.time_ns()
    return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))


def valid(samples, kind):
    return [m for m in samples if isinstance(m, kind)]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--script", required=True)
    p.add_argument("--joints", required=True)
    p.add_argument("--start", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--stop-pid", type=int, help="send this process SIGTERM at --stop-at")
    p.add_argument("--stop-at", type=float)
    args = p.parse_args()
    phases = json.load(open(args.script))
    joints = args.joints.split(",")
    q = [float(x) for x in args.start.split(",")]
    assert len(q) == len(joints)

    dp = DomainParticipant(0)
    joy_w = DataWriter(dp, Topic(dp, "rt/joy", Joy, qos=QOS), qos=QOS)
    js_w = DataWriter(dp, Topic(dp, "rt/joint_states", JointState, qos=QOS), qos=QOS)
    cmd_r = DataReader(dp, Topic(dp, "rt/velocity_controller/commands", Float64MultiArray,
                                 qos=QOS), qos=QOS)
    status_r = DataReader(dp, Topic(dp, "rt/cteleop/status", Float64MultiArray, qos=QOS),
                          qos=QOS)
    diag_r = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray, qos=QOS), qos=QOS)

    log = {"commands": [], "status": [], "states": [], "diagnostics": [], "status_label": None}
    v = [0.0] * len(q)
    start = time.monotonic()
    last = start
    end = start + phases[-1]["until"]
    next_tick = start
    stopped = args.stop_pid is None
    while True:
        now = time.monotonic()
        if now >= end:
            break
        if not stopped and now - start >= args.stop_at:
            os.kill(args.stop_pid, signal.SIGTERM)
            log["stopped_at"] = now - start
            stopped = True
        # (take() also returns "invalid samples": a writer's disposal, at its shutdown.)
        for m in valid(cmd_r.take(N=100), Float64MultiArray):
            v = list(m.data)
            log["commands"].append([now - start, v])
        for m in valid(status_r.take(N=100), Float64MultiArray):
            if m.layout.dim:
                log["status_label"] = m.layout.dim[0].label
            log["status"].append([now - start, [x if x == x else None for x in m.data]])
        for m in valid(diag_r.take(N=100), DiagnosticArray):
            for s in m.status:
                log["diagnostics"].append([now - start, s.level, s.message,
                                           {kv.key: kv.value for kv in s.values}])
        if now >= next_tick:
            # The arm: integrate the last command over the time since the last state.
            dt = now - last
            last = now
            if len(v) == len(q):
                q = [qi + vi * dt for qi, vi in zip(q, v)]
            js_w.write(JointState(header=stamp(), name=joints, position=q,
                                  velocity=v if len(v) == len(q) else [], effort=[]))
            log["states"].append([now - start, q])
            # The person.
            phase = next(ph for ph in phases if now - start < ph["until"])
            if phase.get("axes") is not None:
                joy_w.write(Joy(header=stamp(), axes=phase["axes"],
                                buttons=phase.get("buttons", [0])))
            next_tick += 0.02
        time.sleep(0.002)
    # Whatever arrives in the last moments (the bridge's zero command at shutdown).
    settle = time.monotonic() + 1.5
    while time.monotonic() < settle:
        for m in valid(cmd_r.take(N=100), Float64MultiArray):
            log["commands"].append([time.monotonic() - start, list(m.data)])
        time.sleep(0.01)
    json.dump(log, open(args.out, "w"))


if __name__ == "__main__":
    main()
