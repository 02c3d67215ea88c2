"""The fault catalogue: each fault, what the swarm must do, and how the runner judges it.

Targets are chosen on the paper's V graph (drone 1 hears the leader; 2 and 3 hear 1; 4 hears 2;
5 hears 3 and 2): drone 4 is a leaf (nobody depends on it), drone 3 is a relay that drone 5 can do
without (it also hears 2), drone 2 the one relay drone 4 cannot: "mid-formation drone killed" shows
re-planning the graph (agent/control/replan.py) where it decides whether 4 keeps flying.
Bounds: a stale input is detected within its timeout (own state 0.3 s, neighbour/leader 0.5 s) and
the drone is safe (zero setpoint or PX4 Hold) one or two ticks later; a dead agent is caught by PX4's
COM_OF_LOSS_T (1.0 s). The `safe_within_s` values below add 0.3-0.5 s of slack for 2 shared cores.
The runs and what they fixed: docs/decisions/0025.
"""

from __future__ import annotations

import asyncio
import contextlib
import shutil
import subprocess
import threading
import time
from collections.abc import Callable

from agent.commands.swarm import GroundSession, run_ground
from agent.io.log_format import drone_dir_name
from agent.io.messages import new_epoch
from agent.leader import ACTIVATION_S, REQUEST_SEPARATION_M
from agent.runtime.membership import SILENT_S
from agent.runtime.types import CommandKind, Phase
from sitl.chaos.membership_rows import spare_replaces
from sitl.chaos.plan import (
    COM_OF_LOSS_T,
    HOLD_BEFORE_LAND_S,
    KEEPOUT_M,
    ChaosSkipError,
    FaultPlan,
    Flight,
    Hook,
    Setup,
)
from sitl.chaos.publishers import bogus_seq, foreign_messages, malformed_messages, start_bg, stop_bg
from sitl.modes import FlightMode
from sitl.stack import StackFlight
from sitl.wind import WindParams

FORMATION = frozenset({Phase.FORMATION})
MAX_SPEED_MPS = 8.0
"""The agents' horizontal setpoint limit in the chaos flights (limits.max_speed_mps)."""
DOWN = frozenset({Phase.LANDING, Phase.LANDED})


def restart_leader_with_land(fl: Flight) -> None:
    """The leader process restarts (a new epoch, its counter back at 0) and sends LAND."""
    assert fl.leader is not None
    fl.leader.restart(CommandKind.LAND)


def fault_for(drone: int, fault: str, seconds: float) -> Hook:
    """A stub fault (sitl/faults.py) on `drone` for `seconds`, then off again (a timer thread)."""
    def apply(fl: Flight) -> None:
        fl.launcher.set_fault(drone, fault, True)
        threading.Timer(seconds, fl.launcher.set_fault, args=(drone, fault, False)).start()

    return apply


FILLER = "chaos-filler"
"""The file that fills a row's tmpfs (removed again to give the space back)."""


def log_dir_on_tmpfs(drone: int, size_mb: int) -> Setup:
    """Mount a `size_mb` tmpfs on `drone`'s flight-log directory before its agent starts (root only;
    ChaosSkipError where mount is refused); the teardown keeps a copy of what was on it and unmounts."""
    def setup(stack: StackFlight) -> Callable[[], None]:
        d = stack.flight_dir / drone_dir_name(drone)
        d.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_mb}m", "ddsmc-chaos", str(d)],
                           capture_output=True, text=True, check=False)
        if r.returncode != 0:
            raise ChaosSkipError(f"mount of a tmpfs refused on this host ({(r.stderr or r.stdout).strip()[:120]})")

        def teardown() -> None:
            with contextlib.suppress(OSError):
                (d / FILLER).unlink(missing_ok=True)
                shutil.copytree(d, d.with_name(d.name + "-tmpfs"), dirs_exist_ok=True)
            if subprocess.run(["umount", str(d)], check=False).returncode != 0:
                subprocess.run(["umount", "-l", str(d)], check=False)

        return teardown

    return setup


def fill_log_dir(drone: int) -> Hook:
    """Fill the tmpfs under `drone`'s flight-log directory to the last page (the disk is full)."""
    def apply(fl: Flight) -> None:
        with open(fl.stack.flight_dir / drone_dir_name(drone) / FILLER, "wb", buffering=0) as fh:
            for chunk in (b"\0" * 2**20, b"\0" * 4096, b"\0"):
                with contextlib.suppress(OSError):
                    while fh.write(chunk):
                        pass

    return apply


def empty_log_dir(drone: int) -> Hook:
    return lambda fl: (fl.stack.flight_dir / drone_dir_name(drone) / FILLER).unlink()


def ground_land(fl: Flight) -> None:
    """The operator runs `ddsmc swarm land` (its run_ground as the `ground` identity, a new epoch, re-sent
    for 2 s) on its own thread and Zenoh session, connected to the leader's endpoint."""
    session = GroundSession(CommandKind.LAND, new_epoch())
    fl.ground.append(session)
    run = run_ground(session, fl.swarm, [], [fl.leader_endpoint], "", repeat_s=2.0, wait_s=6.0)
    threading.Thread(target=asyncio.run, args=(run,), name="ground-land", daemon=True).start()


def leader_restart_then_ground_land(fl: Flight) -> None:
    """The leader process restarts (new epoch, counter 0) over the airborne swarm and, as a new leader
    does there, sends HOLD; 2 s later the operator lands the swarm from the ground."""
    assert fl.leader is not None
    fl.leader.restart(CommandKind.HOLD)
    threading.Timer(2.0, ground_land, args=(fl,)).start()


def chaos_on(ids: tuple[int, ...], **spec: float) -> Hook:
    """A hook that gives every agent in `ids` the chaos spec (none: back to no faults)."""
    def apply(fl: Flight) -> None:
        for i in ids:
            fl.set_chaos(i, **spec)

    return apply


def widen(scale: float) -> Hook:
    """The operator commands the configured formation scaled by `scale` (as `ddsmc swarm formation --scale`)."""
    def apply(fl: Flight) -> None:
        assert fl.leader is not None
        problems = fl.leader.request_formation(time.monotonic(), fl.scenario.formation_offsets(None, scale),
                                               REQUEST_SEPARATION_M)
        if problems:
            raise RuntimeError(f"formation change refused: {problems}")

    return apply


def catalogue(drones: int = 5) -> list[FaultPlan]:
    """The full catalogue on the 5-drone V (`ddsmc chaos`); each fault flies its own flight."""
    ids = tuple(range(1, drones + 1))
    leaf, relay, dependant, mid = 4, 3, 5, 2

    def chaos_all(**spec: float) -> Hook:
        return chaos_on(ids, **spec)

    calm = chaos_all()

    def wind_at(mps: float) -> Hook:
        def apply(fl: Flight) -> None:
            fl.launcher.set_wind(WindParams(mean_mps=mps, max_mps=mps + 0.5, direction_deg=90.0, turbulence_mps=0.5), 3)

        return apply

    wind15 = wind_at(15.0)

    def wind_back(fl: Flight) -> None:
        fl.launcher.set_wind(WindParams(mean_mps=2.0, max_mps=3.0, direction_deg=45.0), 3)

    def restart(fl: Flight) -> None:
        fl.kill_agent(leaf)
        # systemd's Restart=on-failure with RestartSec=2: the vehicle sits in PX4 Hold meanwhile.
        threading.Timer(2.0, fl.start_agent, args=(leaf,)).start()

    def restart_without_leader(fl: Flight) -> None:
        fl.silence_leader()
        restart(fl)

    return [
        FaultPlan("neighbour agent killed", f"drone {relay}'s vehicle: PX4 offboard loss -> Hold within "
                  f"{COM_OF_LOSS_T:.0f} s; the leader re-plans: drone {dependant} hears 1 and 2 in place of "
                  f"{relay}, no failsafe; others fly on around the parked drone",
                  lambda fl: fl.kill_agent(relay), target=relay, duration_s=10.0, after_s=0.0,
                  safe=(relay,), safe_within_s=COM_OF_LOSS_T + 0.4, final_phase={dependant: FORMATION},
                  reparented=(dependant,), reparent_within_s=1.0),
        FaultPlan("mid-formation drone killed", f"drone {mid}'s vehicle: PX4 Hold within {COM_OF_LOSS_T:.0f} s; "
                  f"the leader re-plans after {SILENT_S:.1f} s of silence: drone {leaf} (heard only {mid}) hears 1, "
                  f"drone {dependant} hears 1 and 3; re-parented within 1 s, no failsafe, no separation violation; "
                  "the others' error back under 0.1 m within 5 s, or within 4 s of every drone's way to its slot "
                  f"being clear of the parked drone's {KEEPOUT_M:.1f} m keep-out (the guard keeps a drone whose "
                  "slot sweeps past it off that slot: decision 0104)",
                  lambda fl: fl.kill_agent(mid), target=mid, duration_s=8.0, after_s=4.0, safe=(mid,),
                  safe_within_s=COM_OF_LOSS_T + 0.4, final_phase={leaf: FORMATION, dependant: FORMATION},
                  reparented=(leaf, dependant), reparent_within_s=1.0, recover_below_m=0.1, recover_within_s=5.0,
                  recover_after_keepout_s=4.0),
        spare_replaces(drones, mid, leaf, dependant),
        FaultPlan("leader publisher killed", "every drone: no path to the leader -> HOLD within ~0.5 s, "
                  f"then LAND after {HOLD_BEFORE_LAND_S:.0f} s of hold",
                  Flight.silence_leader, duration_s=HOLD_BEFORE_LAND_S + 6.0,
                  after_s=0.0, safe=ids, safe_within_s=1.0, final_phase={i: DOWN for i in ids},
                  healthy=(), ends_flight=True),
        FaultPlan("operator formation change", "the operator commands the V x 1.5; the leader accepts it (separation "
                  "along the transition >= 1.5 m) and flies it from 0.5 s on, no slot faster than 0.5 m/s (6.5 s: "
                  "drone 4's slot moves 3.2 m); no failsafe; the error against the commanded offsets <= 1.0 m "
                  "throughout and back under 0.1 m within 3 s of the blend's end (decision 0104)", widen(1.5),
                  duration_s=10.0, after_s=0.0, final_phase={i: FORMATION for i in ids}, recover_below_m=0.1,
                  recover_within_s=ACTIVATION_S + 6.5 + 3.0),
        FaultPlan("30 % Zenoh packet loss", "no failsafe (timeouts 0.5 s >> gaps of a few 20 ms ticks); "
                  "formation error stays small", chaos_all(loss=0.3, seed=5), calm, duration_s=10.0,
                  final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("200 ms extra delay", "no failsafe (200 ms < 500 ms timeouts); formation error grows a little",
                  chaos_all(delay_s=0.2), calm, duration_s=10.0, final_phase={i: FORMATION for i in ids},
                  max_healthy_error_m=1.0),
        FaultPlan("MAVLink link severed", f"drone {leaf}: own state stale -> HOLD; PX4 offboard loss -> Hold "
                  f"within {COM_OF_LOSS_T:.0f} s; after the link is back: re-joins or lands",
                  lambda fl: fl.launcher.set_fault(leaf, "sever", True),
                  lambda fl: fl.launcher.set_fault(leaf, "sever", False), target=leaf, duration_s=5.0,
                  after_s=10.0, safe=(leaf,), safe_within_s=COM_OF_LOSS_T + 0.4),
        FaultPlan("telemetry frozen", f"drone {leaf}: own state frozen (unchanged while moving) -> HOLD within "
                  "~0.5 s; re-joins when telemetry moves again",
                  lambda fl: fl.launcher.set_fault(leaf, "freeze_telemetry", True),
                  lambda fl: fl.launcher.set_fault(leaf, "freeze_telemetry", False), target=leaf, duration_s=4.0,
                  after_s=8.0, safe=(leaf,), safe_within_s=1.0, final_phase={leaf: FORMATION}),
        FaultPlan("NaN position", f"drone {leaf}: own state not finite / stale -> HOLD within ~0.4 s; re-joins",
                  lambda fl: fl.launcher.set_fault(leaf, "nan_position", True),
                  lambda fl: fl.launcher.set_fault(leaf, "nan_position", False), target=leaf, duration_s=4.0,
                  after_s=8.0, safe=(leaf,), safe_within_s=0.9, final_phase={leaf: FORMATION}),
        FaultPlan("agent SIGKILL + restart", f"drone {leaf}: PX4 Hold within {COM_OF_LOSS_T:.0f} s; the restarted "
                  "agent reconnects mid-air and re-joins the formation", restart, target=leaf, duration_s=2.0,
                  after_s=25.0, safe=(leaf,), safe_within_s=COM_OF_LOSS_T + 0.4, final_phase={leaf: FORMATION}),
        FaultPlan("wind step to 7 m/s", "a wind the vehicles can hold (station-keeping takes 6.6 m/s², 34° of "
                  "tilt, 67 % of PX4's 45°) for 8 s: no failsafe, no collision, the formation error <= 5 m (the "
                  "guards bend it while neighbours close faster than 1.25 m/s at the V's 2.33 m gaps in the "
                  "wind's onset; 1.2 m with the guard off) and back under 0.2 m within 6 s of the wind dropping "
                  "(decision 0104)", wind_at(7.0), wind_back,
                  duration_s=8.0, after_s=6.0, max_healthy_error_m=5.0, recover_below_m=0.2,
                  recover_within_s=8.0 + 6.0, setpoints_within_mps=MAX_SPEED_MPS),
        FaultPlan("wind step to 15 m/s", "a wind beyond the vehicles (station-keeping takes 14.1 m/s², 55° of "
                  "tilt against 45°) for 8 s: they cannot hold, and no agent failsafe acts on wind (PX4's own "
                  "layers and the geofence are the ones that can): the formation is blown downwind together, "
                  "its error reported, not bounded; no collision, every setpoint finite and within the 8 m/s "
                  "limit, none stale; every drone back in FORMATION when the wind has dropped (how fast the law "
                  "closes a 30-45 m excursion is reported, not bounded: decision 0104)",
                  wind15, wind_back, duration_s=8.0, after_s=20.0, max_healthy_error_m=float("inf"),
                  final_phase={i: FORMATION for i in ids}, setpoints_within_mps=MAX_SPEED_MPS),
        FaultPlan("clock jump on one agent", "drone 2's wall clock +1 h for 4 s, then back: its states are "
                  "no reference and no path claim (stamps outside the 10 s window: transit, restart ordering and "
                  "path ages rest on that clock) but every guard still avoids it where it is; drone 4 (hears "
                  "only 2) holds, drone 5 drops 2 and flies on via 3; both re-join once the clock is back "
                  f"(4 s < the {HOLD_BEFORE_LAND_S:.0f} s hold; decision 0104)",
                  lambda fl: fl.set_chaos(2, clock_jump_s=3600.0), lambda fl: fl.set_chaos(2), target=2,
                  duration_s=4.0, safe=(leaf,), safe_within_s=1.0, healthy=(1, relay, dependant),
                  final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("foreign publisher on the swarm keys", "forged ids, wrong types, replays, unknown drone: all "
                  "rejected; no failsafe, formation unaffected",
                  lambda fl: start_bg(fl, foreign_messages(fl), 50.0), stop_bg, duration_s=6.0,
                  final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("bursts of malformed messages", "all dropped by the decoder (counted); no failsafe, formation "
                  "unaffected", lambda fl: start_bg(fl, malformed_messages(fl), 100.0), stop_bg, duration_s=6.0,
                  final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        # Issue 17: faults an adversarial reviewer found.
        FaultPlan("lying neighbour +30 m", "drone 2 reports 30 m north of the truth: drone 4 (hears only 2) "
                  "excludes it (slot/jump check) -> HOLD within ~0.5 s, drone 5 drops 2 and keeps formation via 3; "
                  "nobody follows the lie; 4 re-joins after the lie stops", chaos_on((2,), lie_north_m=30.0),
                  chaos_on((2,)), target=2, duration_s=3.0, after_s=8.0, safe=(4,), safe_within_s=1.0,
                  healthy=(1, 3, 5), final_phase={4: FORMATION, 5: FORMATION}, max_healthy_error_m=0.5),
        FaultPlan("bogus-seq packet", "3 states with seq 2^32-1 on drone 1's key: not believed (a new epoch "
                  "must start low, a jump is bounded): drone 1 is not silenced, no failsafe",
                  lambda fl: start_bg(fl, bogus_seq(fl), 10.0), stop_bg, duration_s=4.0, after_s=6.0,
                  final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("CPU-throttled agent", f"drone {leaf}'s every tick 30 ms late (a throttled CPU): it keeps "
                  "flying, late, no failsafe", chaos_on((leaf,), stall_s=0.03), chaos_on((leaf,)), target=leaf,
                  duration_s=6.0, after_s=4.0, final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("restart mid-air without leader", f"leader silent and drone {leaf}'s agent restarted: it finds "
                  f"its vehicle airborne, holds, and lands after {HOLD_BEFORE_LAND_S:.0f} s like the rest",
                  restart_without_leader, duration_s=HOLD_BEFORE_LAND_S + 8.0, after_s=0.0, safe=ids,
                  safe_within_s=COM_OF_LOSS_T + 0.4, final_phase={i: DOWN for i in ids}, healthy=(),
                  ends_flight=True),
        FaultPlan("leader restart then LAND", "a new leader process (new epoch, counter at 0) sends LAND: every "
                  "drone lands within ~0.5 s", restart_leader_with_land, duration_s=4.0,
                  after_s=0.0, safe=ids, safe_within_s=1.0, final_phase={i: DOWN for i in ids}, healthy=(),
                  ends_flight=True),
        *px4_and_sensor_rows(ids),
    ]


def px4_and_sensor_rows(ids: tuple[int, ...]) -> list[FaultPlan]:
    """Issue 17's rows that act through the stub's own hooks: what PX4 does by itself (the pilot's RC
    switch, its own Return, a refused mode switch), what its sensors say (a GPS jump, the battery), a
    full disk under the flight log, and the operator's `ddsmc swarm land`."""
    leaf, relay, mid = 4, 3, 2
    others = tuple(i for i in ids if i != leaf)

    def refuse_offboard(fl: Flight) -> None:
        fl.launcher.set_fault(leaf, "refuse_offboard", True)
        # Half a second without a position makes the leaf hold; every offboard start after it is refused.
        fault_for(leaf, "nan_position", 0.5)(fl)

    def hold_swarm(fl: Flight) -> None:
        assert fl.leader is not None
        fl.leader.command(CommandKind.HOLD)

    return [
        FaultPlan("own GPS jump 25 m", f"drone {leaf}'s GPS reports it 25 m north of the truth for 3 s: the fix is "
                  "off its dead-reckoned track, not followed: HOLD at once, it moves < 1 m (never chases the jump), "
                  "nobody else reacts; re-joins after", fault_for(leaf, "gps_jump", 3.0), target=leaf,
                  duration_s=3.0, after_s=8.0, safe=(leaf,), safe_within_s=1.0, detect_within_s=0.5,
                  target_moved_max_m=1.0, final_phase={leaf: FORMATION}, max_healthy_error_m=0.5),
        FaultPlan("pilot takeover on one drone", f"the pilot switches drone {mid} to POSCTL (RC): its agent sees "
                  "PX4's mode within ~1 s, goes PILOT, sends nothing and does not take it back (the leader's "
                  f"re-sent START does not count); {mid} stays an obstacle, no reference: the leader re-plans "
                  f"around it as around any departed drone (drone {leaf}, which heard only {mid}, hears 1; drone 5 "
                  "hears 1 and 3), and both fly on in formation around it; their error back under 0.1 m within "
                  f"4 s of every drone's way to its slot being clear of its {KEEPOUT_M:.1f} m keep-out, as in the "
                  "mid-formation row (the mean error up to 1.5 m meanwhile: drone 4 waits behind the parked drone)",
                  lambda fl: fl.launcher.pilot_takeover(mid), target=mid, duration_s=12.0, after_s=0.0,
                  safe=(mid,), safe_within_s=2.5, detect_within_s=1.5, reparented=(leaf, 5), reparent_within_s=2.0,
                  recover_below_m=0.1, recover_within_s=5.0, recover_after_keepout_s=4.0, max_healthy_error_m=1.5,
                  final_phase={mid: frozenset({Phase.PILOT}), leaf: FORMATION, 5: FORMATION},
                  final_mode={mid: frozenset({FlightMode.POSCTL})}),
        FaultPlan("PX4 RTL on one drone", f"PX4 starts a Return on drone {leaf} by itself (a geofence breach): its "
                  "agent sees the mode within ~1 s, goes AUTOPILOT, sends nothing; PX4 climbs and flies it home; "
                  "the others fly on around it", lambda fl: fl.launcher.px4_return(leaf), target=leaf,
                  duration_s=8.0, after_s=0.0, safe=(leaf,), safe_within_s=0.5, detect_within_s=1.5,
                  final_phase={leaf: frozenset({Phase.AUTOPILOT}), **{i: FORMATION for i in others}},
                  final_mode={leaf: frozenset({FlightMode.RTL})}, max_healthy_error_m=0.5),
        FaultPlan("battery low in HOLD", f"the operator holds the swarm; 4 s later drone {relay}'s battery falls "
                  "to 10 % (land below 15 %): it lands within ~2 s (the ladder runs in HOLD too), the others hold",
                  lambda fl: fl.launcher.set_battery(relay, 10.0), prepare=hold_swarm, target=relay, start_s=4.0,
                  duration_s=6.0, after_s=0.0, detect_within_s=2.0, healthy=(),
                  final_phase={relay: DOWN, **{i: frozenset({Phase.HOLD}) for i in ids if i != relay}}),
        FaultPlan("persistent offboard refusal", f"drone {leaf} loses its position for 0.5 s (holds) and PX4 then "
                  "refuses every switch to OFFBOARD (TEMPORARILY_REJECTED): retries back off 1, 2, 4 s, at most 5 "
                  f"FORMATION entries, then it lands (5th refusal or the {HOLD_BEFORE_LAND_S:.0f} s hold); no "
                  "flapping, the others fly on", refuse_offboard,
                  lambda fl: fl.launcher.set_fault(leaf, "refuse_offboard", False), target=leaf, duration_s=20.0,
                  after_s=0.0, safe=(leaf,), safe_within_s=1.0, max_formation_entries=5,
                  final_phase={leaf: DOWN, **{i: FORMATION for i in others}}, max_healthy_error_m=0.5),
        FaultPlan("disk full", f"drone {leaf}'s flight-log directory (a 48 MB tmpfs) is full for 4 s: the writer "
                  "reports it once (one ERROR line; the warning 'flight log not written' in the diag from then until "
                  "writes succeed again), the agent keeps flying, no failsafe; only the log of those seconds is "
                  "lost", fill_log_dir(leaf), empty_log_dir(leaf), target=leaf, duration_s=4.0, after_s=4.0,
                  flight_log=True, setup=log_dir_on_tmpfs(leaf, 48), diag_warning="flight log not written",
                  final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("ground LAND (ddsmc swarm land)", "the operator lands the flying swarm with `ddsmc swarm land`: "
                  "every drone LANDING within 2 s of the tool's first LAND, all down", ground_land, duration_s=6.0,
                  after_s=0.0, safe=ids, safe_within_s=4.0, final_phase={i: DOWN for i in ids}, healthy=(),
                  ground_acted_within_s=2.0, ends_flight=True),
        FaultPlan("leader restart, then ground LAND", "the leader process restarts mid-flight (new epoch, counter "
                  "0; it holds the airborne swarm), 2 s later `ddsmc swarm land`: every drone LANDING within 2 s of "
                  "the tool's first LAND", leader_restart_then_ground_land, duration_s=8.0, after_s=0.0, safe=ids,
                  safe_within_s=1.5, final_phase={i: DOWN for i in ids}, healthy=(), ground_acted_within_s=2.0,
                  ends_flight=True),
    ]


def ci_programme() -> list[FaultPlan]:
    """The fast part on 3 drones, one flight (1 hears the leader, 2 and 3 hear 1): a malformed
    burst, NaN position on drone 3 (hold, re-join), 30 % loss, then drone 3's agent killed."""
    ids = (1, 2, 3)
    return [
        FaultPlan("bursts of malformed messages", "dropped, no failsafe",
                  lambda fl: start_bg(fl, malformed_messages(fl), 100.0), stop_bg, start_s=6.0,
                  duration_s=2.0, after_s=0.0, final_phase={i: FORMATION for i in ids}, max_healthy_error_m=0.5),
        FaultPlan("NaN position", "drone 3 HOLD, re-joins", lambda fl: fl.launcher.set_fault(3, "nan_position", True),
                  lambda fl: fl.launcher.set_fault(3, "nan_position", False), target=3, start_s=0.5, duration_s=2.0,
                  after_s=4.0, safe=(3,), safe_within_s=0.9, final_phase={3: FORMATION}),
        FaultPlan("30 % Zenoh packet loss", "no failsafe",
                  chaos_on(ids, loss=0.3, seed=5), chaos_on(ids),
                  start_s=0.0, duration_s=3.0, after_s=0.0, final_phase={i: FORMATION for i in ids},
                  max_healthy_error_m=0.5),
        FaultPlan("neighbour agent killed", "drone 3's vehicle PX4 Hold", lambda fl: fl.kill_agent(3), target=3,
                  start_s=0.5, duration_s=2.0, after_s=0.0, safe=(3,), safe_within_s=COM_OF_LOSS_T + 0.4,
                  final_phase={1: FORMATION, 2: FORMATION}),
    ]
