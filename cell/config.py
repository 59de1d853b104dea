"""The cell configuration: joints, gun node, bus, cycle, Zenoh and run records.

Loaded from YAML into frozen dataclasses. Every key is checked: unknown keys, missing keys, wrong types and
values out of range raise :class:`ConfigError` naming the file, the key path and the reason. All values are
SI (metres, radians, seconds, litres per minute) except ``counts_per_unit`` and ``offset_counts``, which only
the drivers use.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ductpaint.cell.yamlread import Reader, kind_of, read_yaml

JOINT_KINDS = ("prismatic", "revolute")
UNIT_OF_KIND = {"prismatic": "m", "revolute": "rad"}
# the physical range of a joint's figures, per kind (m or rad; per s, s², s³): far beyond any arm of the
# cell's class, and small enough that nothing built from them overflows
_POSITION_MAX = {"prismatic": 100.0, "revolute": 20.0 * 3.141592653589793}
_VELOCITY_MAX = {"prismatic": 10.0, "revolute": 100.0}
_ACCELERATION_MAX = {"prismatic": 1000.0, "revolute": 10_000.0}
_JERK_MAX = {"prismatic": 1e6, "revolute": 1e7}

# CiA 402 quick stop option code (0x605A) values that stop the axis under control, and what each does; 0
# (disable drive function: the axis coasts, a vertical axis falls onto its brake) and the manufacturer-specific
# negative values are refused
QUICK_STOP_OPTIONS = {
    1: "slow down on the slow-down ramp, then switch on disabled",
    2: "slow down on the quick-stop ramp, then switch on disabled",
    3: "slow down on the current limit, then switch on disabled",
    4: "slow down on the voltage limit, then switch on disabled",
    5: "slow down on the slow-down ramp, then stay in quick stop active",
    6: "slow down on the quick-stop ramp, then stay in quick stop active",
    7: "slow down on the current limit, then stay in quick stop active",
    8: "slow down on the voltage limit, then stay in quick stop active",
}


@dataclass(frozen=True)
class Identity:
    """What a node's identity object 0x1018 must say (``ductpaint bus scan``); None: not checked."""

    vendor_id: int | None = None  # 0x1018:01
    product_code: int | None = None  # 0x1018:02
    revision_min: int | None = None  # 0x1018:03 at least this (major revision in the high 16 bits)


# CiA 402 homing methods (0x6098): 1..35 and 37 (36 is reserved); negative ones are manufacturer-specific
HOMING_METHODS = (*range(1, 36), 37)
HOMING_TIMEOUT_S = 60.0
JOG_VELOCITY_SHARE = 0.1  # jog.max_velocity when cell.yaml gives none: this share of velocity_max


@dataclass(frozen=True)
class Homing:
    """How a joint with an incremental encoder finds its reference (CiA 402 homing mode 6). SI units; the drivers
    turn them into the drive's objects: 0x6098 method, 0x6099:01 / :02 search and zero speeds, 0x609A
    acceleration, 0x607C home offset (the counts of ``offset``)."""

    method: int
    speed_search: float  # [m/s | rad/s] to find the switch
    speed_zero: float  # [m/s | rad/s] to find the zero (index pulse, switch edge)
    acceleration: float  # [m/s² | rad/s²]
    offset: float  # [m | rad] the joint position of the home reference
    timeout_s: float = HOMING_TIMEOUT_S  # a homing that takes longer is stopped and reported failed


@dataclass(frozen=True)
class JointConfig:
    """One axis. ``counts = sign * counts_per_unit * position + offset_counts`` (position in m or rad)."""

    name: str
    kind: str  # "prismatic" | "revolute"
    node_id: int
    counts_per_unit: float
    sign: int
    offset_counts: int
    position_min: float
    position_max: float
    velocity_max: float
    acceleration_max: float
    jerk_max: float
    following_error_window: float
    eds: Path | None  # device file of the drive; None = the drive shipped with ductpaint
    quick_stop_option: int = 2  # 0x605A, written at boot: one of QUICK_STOP_OPTIONS
    identity: Identity | None = None
    homing: Homing | None = None  # how the drive finds its zero (an incremental encoder); None: no homing block
    # ``absolute: true``: the drive reports the true position from power-on, no homing before a job. A joint
    # with neither is undeclared: the cell loads, but no job starts until cell.yaml says which it is
    absolute: bool = False
    jog_max_velocity: float = 0.0  # [m/s | rad/s] hold-to-run jog (0: JOG_VELOCITY_SHARE of velocity_max)

    @property
    def unit(self) -> str:
        return UNIT_OF_KIND[self.kind]


@dataclass(frozen=True)
class GunConfig:
    node_id: int
    valve_on_delay_s: float
    valve_off_delay_s: float
    flux_min_l_min: float
    flux_max_l_min: float
    eds: Path | None
    identity: Identity | None = None


@dataclass(frozen=True)
class BusConfig:
    interface: str  # python-can interface name: socketcan, virtual, ...
    channel: str
    bitrate: int
    load_budget: float  # largest allowed share of the bit rate used per cycle
    frame_sharing: bool  # two axes per RPDO by dummy mapping, where the drives allow it


@dataclass(frozen=True)
class HeartbeatConfig:
    master_node_id: int
    master_period_s: float  # the master's heartbeat, sent from the control cycle
    node_period_s: float  # heartbeat producer time configured on every node
    consumer_timeout_s: float  # how long a missing heartbeat is tolerated (both directions)


@dataclass(frozen=True)
class ZenohConfig:
    mode: str  # "peer" | "client"
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    prefix: str  # key prefix, ductpaint/<cell>
    config_file: Path | None  # extra Zenoh settings (access control, TLS); JSON5


@dataclass(frozen=True)
class FixtureConfig:
    """Where the duct's fixture can hold the inlet relative to the boom (the plan's placement) [m]:
    the boom base this far behind the inlet, the boom axis this far above / to the right of the inlet axis."""

    behind_m: tuple[float, float] = (1.9, 1.9)
    height_m: tuple[float, float] = (0.0, 0.0)
    lateral_m: tuple[float, float] = (0.0, 0.0)
    nominal_behind_m: float = 1.9  # the placement a plan uses unless told otherwise


@dataclass(frozen=True)
class CellConfig:
    name: str
    joints: tuple[JointConfig, ...]
    gun: GunConfig
    bus: BusConfig
    heartbeat: HeartbeatConfig
    period_s: float
    zenoh: ZenohConfig
    run_dir: Path
    plans_dir: Path  # the only folder ``load`` over Zenoh takes plans from; relative plan paths resolve here
    source: Path | None = None
    homing_order: tuple[str, ...] = ()  # the joints with ``homing``, in the order ``cmd home all`` homes them
    update_failure_cycles: int = 50  # the job's update failing this many cycles in a row disables the drives
    fixture: FixtureConfig = FixtureConfig()

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint(self, name: str) -> JointConfig:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)


_JOINT_KEYS = {
    "name", "kind", "node_id", "counts_per_unit", "sign", "offset_counts", "position_min", "position_max",
    "velocity_max", "acceleration_max", "jerk_max", "following_error_window", "eds",
    "quick_stop_option", "identity", "homing", "absolute", "jog",
}
_JOINT_REQUIRED = _JOINT_KEYS - {"eds", "offset_counts", "sign", "quick_stop_option", "identity", "homing",
                                 "absolute", "jog"}
_HOMING_KEYS = {"method", "speed_search", "speed_zero", "acceleration", "offset", "timeout_s"}
_U32 = 2**32 - 1


def _identity(r: Reader) -> Identity | None:
    if not r.has("identity"):
        return None
    ir = r.sub("identity")
    ir.mapping({"vendor_id", "product_code", "revision_min"}, set())
    return Identity(ir.opt_int("vendor_id", lo=0, hi=_U32), ir.opt_int("product_code", lo=0, hi=_U32),
                    ir.opt_int("revision_min", lo=0, hi=_U32))


def _homing(r: Reader, kind: str, vmax: float, amax: float, counts: float, sign: int, offset: int
            ) -> Homing | None:
    absolute = r.bool("absolute", False)
    if not r.has("homing"):
        if r.has("absolute") and not absolute:
            raise r.fail("false needs a homing block (homing: {method, speed_search, speed_zero, acceleration, "
                         "offset})", "absolute")
        return None
    if absolute:
        raise r.fail("a joint has either homing (an incremental encoder) or absolute: true, not both", "absolute")
    hr = r.sub("homing")
    hr.mapping(_HOMING_KEYS, _HOMING_KEYS - {"timeout_s"})
    method = hr.int("method")
    if method not in HOMING_METHODS:
        raise hr.fail(f"must be a CiA 402 homing method 1..35 or 37 (0x6098), got {method}", "method")
    h = Homing(method=method,
               speed_search=hr.num("speed_search", lo=0.0, lo_open=True, hi=vmax),
               speed_zero=hr.num("speed_zero", lo=0.0, lo_open=True, hi=vmax),
               acceleration=hr.num("acceleration", lo=0.0, lo_open=True, hi=amax),
               offset=hr.num("offset", lo=-_POSITION_MAX[kind], hi=_POSITION_MAX[kind]),
               timeout_s=hr.num("timeout_s", HOMING_TIMEOUT_S, lo=0.1, hi=3600.0))
    c = sign * counts * h.offset + offset
    if not -(2**31) <= c <= 2**31 - 1:
        raise hr.fail(f"{h.offset:g} maps to {c:.0f} counts, outside INTEGER32 (0x607C)", "offset")
    for key in ("speed_search", "speed_zero", "acceleration"):
        if getattr(h, key) * counts > _U32:
            raise hr.fail(f"{getattr(h, key):g} maps to more than UNSIGNED32 counts", key)
    return h


def _jog(r: Reader, vmax: float) -> float:
    if not r.has("jog"):
        return JOG_VELOCITY_SHARE * vmax
    jr = r.sub("jog")
    jr.mapping({"max_velocity"}, {"max_velocity"})
    return jr.num("max_velocity", lo=0.0, lo_open=True, hi=vmax)


def _joint(r: Reader, base: Path) -> JointConfig:
    r.mapping(_JOINT_KEYS, _JOINT_REQUIRED)
    kind = r.str("kind", choices=JOINT_KINDS)
    pmin = r.num("position_min", lo=-_POSITION_MAX[kind], hi=_POSITION_MAX[kind])
    pmax = r.num("position_max", lo=-_POSITION_MAX[kind], hi=_POSITION_MAX[kind])
    if pmax <= pmin:
        raise r.fail(f"must be greater than position_min ({pmin:g}), got {pmax:g}", "position_max")
    sign = r.int("sign", 1)
    if sign not in (-1, 1):
        raise r.fail(f"must be 1 or -1, got {sign}", "sign")
    counts = r.num("counts_per_unit", lo=0.0, lo_open=True, hi=1e9)
    offset = r.int("offset_counts", 0, lo=-(2**31), hi=2**31 - 1)
    for p in (pmin, pmax):
        c = sign * counts * p + offset
        if not -(2**31) <= c <= 2**31 - 1:
            raise r.fail(f"position limit {p:g} maps to {c:.0f} counts, outside INTEGER32", "counts_per_unit")
    option = r.data.get("quick_stop_option", 2)
    if isinstance(option, bool) or not isinstance(option, int) or option not in QUICK_STOP_OPTIONS:
        allowed = "; ".join(f"{k} = {v}" for k, v in QUICK_STOP_OPTIONS.items())
        got = repr(option) if not isinstance(option, int) or abs(option) < 1000 else kind_of(option)
        raise r.fail(f"must be a CiA 402 quick stop option code (0x605A) that stops the axis, got {got}; "
                     f"allowed: {allowed}", "quick_stop_option")
    vmax = r.num("velocity_max", lo=0.0, lo_open=True, hi=_VELOCITY_MAX[kind])
    amax = r.num("acceleration_max", lo=0.0, lo_open=True, hi=_ACCELERATION_MAX[kind])
    return JointConfig(
        name=r.str("name"),
        kind=kind,
        node_id=r.int("node_id", lo=1, hi=127),
        counts_per_unit=counts,
        sign=sign,
        offset_counts=offset,
        position_min=pmin,
        position_max=pmax,
        velocity_max=vmax,
        acceleration_max=amax,
        jerk_max=r.num("jerk_max", lo=0.0, lo_open=True, hi=_JERK_MAX[kind]),
        following_error_window=r.num("following_error_window", lo=0.0, lo_open=True, hi=pmax - pmin),
        eds=r.path_or_none("eds", base),
        quick_stop_option=option,
        identity=_identity(r),
        homing=_homing(r, kind, vmax, amax, counts, sign, offset),
        absolute=r.bool("absolute", False),
        jog_max_velocity=_jog(r, vmax),
    )


def _gun(r: Reader, base: Path) -> GunConfig:
    keys = {"node_id", "valve_on_delay_s", "valve_off_delay_s", "flux_min_l_min", "flux_max_l_min", "eds",
            "identity"}
    r.mapping(keys, keys - {"eds", "identity"})
    fmin = r.num("flux_min_l_min", lo=0.0)
    fmax = r.num("flux_max_l_min", lo=0.0, lo_open=True, hi=10.0)
    if fmax <= fmin:
        raise r.fail(f"must be greater than flux_min_l_min ({fmin:g}), got {fmax:g}", "flux_max_l_min")
    return GunConfig(
        node_id=r.int("node_id", lo=1, hi=127),
        valve_on_delay_s=r.num("valve_on_delay_s", lo=0.0, hi=1.0),
        valve_off_delay_s=r.num("valve_off_delay_s", lo=0.0, hi=1.0),
        flux_min_l_min=fmin,
        flux_max_l_min=fmax,
        eds=r.path_or_none("eds", base),
        identity=_identity(r),
    )


def _bus(r: Reader) -> BusConfig:
    keys = {"interface", "channel", "bitrate", "load_budget", "frame_sharing"}
    r.mapping(keys, {"interface", "channel", "bitrate"})
    return BusConfig(
        interface=r.str("interface"),
        channel=r.str("channel"),
        bitrate=r.int("bitrate", lo=10_000, hi=1_000_000),
        load_budget=r.num("load_budget", 0.7, lo=0.0, lo_open=True, hi=1.0),
        frame_sharing=r.bool("frame_sharing", False),
    )


def _heartbeat(r: Reader, period_s: float) -> HeartbeatConfig:
    keys = {"master_node_id", "master_period_s", "node_period_s", "consumer_timeout_s"}
    r.mapping(keys, set())
    hb = HeartbeatConfig(
        master_node_id=r.int("master_node_id", 0x7F, lo=1, hi=127),
        master_period_s=r.num("master_period_s", 0.1, lo=0.001, hi=10.0),
        node_period_s=r.num("node_period_s", 0.1, lo=0.001, hi=10.0),
        consumer_timeout_s=r.num("consumer_timeout_s", 0.3, lo=0.002, hi=30.0),
    )
    if hb.master_period_s < period_s:
        raise r.fail(f"must be at least the cycle period ({period_s:g} s)", "master_period_s")
    for key in ("master_period_s", "node_period_s"):
        if hb.consumer_timeout_s <= getattr(hb, key):
            raise r.fail(f"must exceed {key} ({getattr(hb, key):g} s)", "consumer_timeout_s")
    return hb


def _zenoh(r: Reader, cell_name: str, base: Path) -> ZenohConfig:
    keys = {"mode", "listen", "connect", "prefix", "config_file"}
    r.mapping(keys, set())
    mode = r.str("mode", "peer", choices=("peer", "client"))
    listen = r.str_list("listen", ["tcp/127.0.0.1:7447"] if mode == "peer" else [])
    connect = r.str_list("connect", [])
    for key, eps in (("listen", listen), ("connect", connect)):
        for ep in eps:
            if "/" not in ep or ep.split("/", 1)[0] not in ("tcp", "udp", "tls", "quic", "unixsock-stream"):
                raise r.fail(f"not a Zenoh endpoint (like tcp/127.0.0.1:7447): {ep!r}", key)
    if mode == "client" and not connect:
        raise r.fail("a client needs at least one endpoint to connect to", "connect")
    prefix = r.str("prefix", f"ductpaint/{cell_name}")
    if any(ch in prefix for ch in "*$?#") or prefix.startswith("/") or prefix.endswith("/"):
        raise r.fail(f"not a plain key expression: {prefix!r}", "prefix")
    return ZenohConfig(mode, listen, connect, prefix, r.path_or_none("config_file", base))


def _fixture(r: Reader) -> FixtureConfig:
    keys = {"boom_behind_inlet_m", "behind_range_m", "height_range_m", "lateral_range_m"}
    r.mapping(keys, set())
    nominal = r.num("boom_behind_inlet_m", 1.9, lo=0.5, hi=5.0)
    ranges = {}
    for key, default, lo, hi in (("behind_range_m", (nominal, nominal), 0.5, 5.0),
                                 ("height_range_m", (0.0, 0.0), -0.5, 0.5),
                                 ("lateral_range_m", (0.0, 0.0), -0.5, 0.5)):
        pair = tuple(r.num_list(key, length=2, lo=lo)) if r.has(key) else default
        if pair[0] > pair[1] or pair[1] > hi:
            raise r.fail(f"expected [low, high] with low <= high <= {hi:g}, got {list(pair)}", key)
        ranges[key] = pair
    b = ranges["behind_range_m"]
    if not b[0] <= nominal <= b[1]:
        raise r.fail(f"must lie within behind_range_m {list(b)}, got {nominal:g}", "boom_behind_inlet_m")
    return FixtureConfig(b, ranges["height_range_m"], ranges["lateral_range_m"], nominal)


_TOP_KEYS = {"name", "period_s", "joints", "gun", "bus", "heartbeat", "zenoh", "run_dir", "plans_dir",
             "update_failure_cycles", "fixture", "homing_order"}


def _homing_order(r: Reader, joints: tuple[JointConfig, ...]) -> tuple[str, ...]:
    """The order ``cmd home all`` homes in: as cell.yaml states it, else the boom stages (prismatic) first, then
    the wrist (revolute), each in the joints' order. It names every joint with ``homing`` once, and no other."""
    homed = [j.name for j in joints if j.homing is not None]
    if not r.has("homing_order"):
        kinds = {j.name: j.kind for j in joints}
        return tuple(sorted(homed, key=lambda n: kinds[n] != "prismatic"))
    order = r.str_list("homing_order")
    for name in order:
        if name not in homed:
            why = "has no homing block" if name in {j.name for j in joints} else "is not a joint"
            raise r.fail(f"{name!r} {why} (joints with homing: {', '.join(homed) or 'none'})", "homing_order")
        if order.count(name) > 1:
            raise r.fail(f"{name!r} named twice", "homing_order")
    missing = [n for n in homed if n not in order]
    if missing:
        raise r.fail(f"does not name {', '.join(missing)} (every joint with homing, once)", "homing_order")
    return order


def parse_cell(data: Any, file: str = "<cell>", base: Path | None = None) -> CellConfig:
    """Validate a parsed YAML document; relative paths are resolved against ``base``."""
    base = base or Path.cwd()
    r = Reader(file, data)
    r.mapping(_TOP_KEYS, {"name", "joints", "gun", "bus"})
    name = r.str("name")
    if not all(ch.isalnum() or ch in "-_" for ch in name):
        raise r.fail(f"use letters, digits, '-' and '_' only, got {name!r}", "name")
    period = r.num("period_s", 0.004, lo=0.001, hi=0.010)
    update_failure_cycles = r.int("update_failure_cycles", 50, lo=1, hi=round(1.0 / period))
    jr = r.sub("joints")
    if not isinstance(jr.data, list) or not jr.data:
        raise jr.fail(f"expected a non-empty list of joints, got {kind_of(jr.data)}")
    joints = tuple(_joint(jr.sub(i), base) for i in range(len(jr.data)))
    gun = _gun(r.sub("gun"), base)
    seen_names: dict[str, int] = {}
    seen_nodes: dict[int, str] = {gun.node_id: "gun"}
    for i, j in enumerate(joints):
        if j.name in seen_names:
            raise jr.fail(f"joint name {j.name!r} used twice (joints[{seen_names[j.name]}])", i)
        seen_names[j.name] = i
        if j.node_id in seen_nodes:
            raise jr.fail(f"node_id {j.node_id} already used by {seen_nodes[j.node_id]}", i)
        seen_nodes[j.node_id] = f"joint {j.name}"
    hb = _heartbeat(r.sub("heartbeat") if r.has("heartbeat") else Reader(file, {}, "heartbeat"), period)
    if hb.master_node_id in seen_nodes:
        raise r.fail(f"master_node_id {hb.master_node_id} is used by {seen_nodes[hb.master_node_id]}",
                     "heartbeat")
    zr = r.sub("zenoh") if r.has("zenoh") else Reader(file, {}, "zenoh")
    run_dir = r.path_or_none("run_dir", base) or (base / "runs")
    plans_dir = r.path_or_none("plans_dir", base) or (base / "plans")
    return CellConfig(
        name=name,
        joints=joints,
        gun=gun,
        bus=_bus(r.sub("bus")),
        heartbeat=hb,
        period_s=period,
        zenoh=_zenoh(zr, name, base),
        run_dir=run_dir,
        plans_dir=plans_dir,
        source=None,
        homing_order=_homing_order(r, joints),
        update_failure_cycles=update_failure_cycles,
        fixture=_fixture(r.sub("fixture")) if r.has("fixture") else FixtureConfig(),
    )


def load_cell(path: str | Path) -> CellConfig:
    """Read and validate a cell configuration file."""
    path = Path(path)
    cfg = parse_cell(read_yaml(path), str(path), path.resolve().parent)
    return replace(cfg, source=path.resolve())
