"""Tests for flockenv.config and the scenario registry: building, overrides, validation."""

import dataclasses
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

import flockenv
from flockenv.config import FlockConfig, flat_keys, make_config
from flockenv.scenarios import list_scenarios, param_specs, scenario_defaults, scenario_task

SCENARIOS = list_scenarios()

REQUIRED_KEYS = ("n_agents", "max_seconds", "dt_physics", "dt_decision", "tau_ctrl", "a_max",
                 "v_max", "noise_sigma", "gps_sigma", "comm_range", "comm_delay", "comm_jitter",
                 "comm_rate", "packet_loss", "r_collision", "arena_size")


# --- scenarios and keys -----------------------------------------------------


def test_known_scenarios_are_registered():
    assert {"flocking", "ring-arena", "tracking"} <= set(SCENARIOS)
    assert len(SCENARIOS) == len(set(SCENARIOS))


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_scenario_config_builds(scenario):
    cfg = make_config(scenario)
    assert isinstance(cfg, FlockConfig)
    assert cfg.scenario == scenario
    assert cfg.n_steps >= 1


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_scenario_defaults_are_applied(scenario):
    flat = make_config(scenario).flat()
    for key, value in scenario_defaults(scenario).items():
        if isinstance(value, tuple):  # points are normalised to nested tuples of floats
            assert flat[key] == value, key
        else:
            assert flat[key] == pytest.approx(value), key


def test_a_config_knows_its_scenarios_parameters_whatever_was_imported_first():
    # the config reads a scenario's parameters from the registry below it, so a config built
    # in a fresh interpreter, before anything imported the scenarios, is the same config
    code = ("from flockenv.config import FlockConfig; "
            "c = FlockConfig(scenario='predator'); print(c.param('predator_speed'), len(c.params)); "
            "print(FlockConfig(scenario='predator', params=(('predator_speed', 5.0),)).params)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    first, second = out.stdout.strip().split("\n")
    assert first == "3.0 4"
    assert "('predator_speed', 5.0)" in second
    built_in = [s for s in list_scenarios() if scenario_task(s).params]
    assert "predator" in built_in and "moving-obstacle" in built_in
    for s in built_in:  # every built-in scenario's own parameters, checked as register checks
        assert not set(param_specs(s)) & set(flat_keys()), s
        assert make_config(s).params == tuple(sorted((k, m["default"]) for k, m in param_specs(s).items()))


def test_flat_keys_cover_the_documented_parameters():
    keys = flat_keys()
    missing = [k for k in REQUIRED_KEYS if k not in keys]
    assert not missing


def test_flat_matches_flat_keys():
    assert set(make_config("flocking").flat()) == set(flat_keys())


# --- overrides ----------------------------------------------------------------


def test_override_applies():
    cfg = make_config("flocking", comm_delay=1.0)
    assert cfg.radio.comm_delay == 1.0
    assert make_config("flocking").radio.comm_delay != 1.0


def test_overrides_of_several_sections():
    cfg = make_config("flocking", comm_delay=1.0, comm_jitter=0.5, n_agents=20, gps_sigma=0.0,
                      w_phi=2.0)
    assert (cfg.radio.comm_delay, cfg.radio.comm_jitter) == (1.0, 0.5)
    assert cfg.n_agents == 20
    assert cfg.gps.gps_sigma == 0.0
    assert cfg.reward.w_phi == 2.0
    assert cfg.scenario == "flocking"


def test_replace_returns_new_config_and_leaves_old_unchanged():
    cfg = make_config("flocking")
    before = cfg.to_dict()
    new = cfg.replace(comm_delay=1.0, n_agents=20)
    assert new is not cfg
    assert new.radio.comm_delay == 1.0 and new.n_agents == 20
    assert cfg.to_dict() == before
    assert cfg.radio.comm_delay == 0.4 and cfg.n_agents == 10
    assert new.scenario == cfg.scenario
    # Untouched parameters are carried over.
    assert new.physics == cfg.physics and new.arena == cfg.arena


def test_config_is_frozen():
    cfg = make_config("flocking")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_agents = 3  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.radio.comm_delay = 3.0  # type: ignore[misc]


def test_ints_stay_ints_and_floats_become_floats():
    cfg = make_config("flocking", n_agents=20, dim=2, n_neighbors=4)
    assert type(cfg.n_agents) is int and cfg.n_agents == 20
    assert type(cfg.physics.dim) is int
    assert type(cfg.obs.n_neighbors) is int and cfg.obs.n_neighbors == 4
    # A whole float for an int field becomes an int.
    cfg = cfg.replace(n_agents=12.0)
    assert type(cfg.n_agents) is int and cfg.n_agents == 12
    # An int for a float field becomes a float.
    cfg = make_config("flocking", comm_delay=1, max_seconds=30)
    assert type(cfg.radio.comm_delay) is float and cfg.radio.comm_delay == 1.0
    assert type(cfg.max_seconds) is float


def test_derived_schedule():
    cfg = make_config("flocking", max_seconds=10.0, dt_physics=0.01, dt_decision=0.2,
                      gps_rate=5.0, comm_rate=10.0)
    assert cfg.ticks_per_decision == 20
    assert cfg.gps_ticks == 20
    assert cfg.comm_ticks == 10
    assert cfg.n_steps == 50
    assert cfg.n_neighbors == cfg.n_agents - 1
    assert make_config("flocking", n_neighbors=3).n_neighbors == 3


# --- invalid values -----------------------------------------------------------

# (id, overrides, text the message must contain)
INVALID = [
    ("n_agents=0", dict(n_agents=0), "n_agents"),
    ("n_agents=2.5", dict(n_agents=2.5), "n_agents"),
    ("n_agents=True", dict(n_agents=True), "n_agents"),
    ("max_seconds=0", dict(max_seconds=0), "max_seconds"),
    ("max_seconds<dt_decision", dict(max_seconds=0.1), "max_seconds"),
    ("dt_physics=0", dict(dt_physics=0), "dt_physics"),
    ("dt_physics=-0.01", dict(dt_physics=-0.01), "dt_physics"),
    ("dt_decision=0.015", dict(dt_decision=0.015), "dt_decision"),
    ("tau_ctrl=0", dict(tau_ctrl=0), "tau_ctrl"),
    ("a_max=-1", dict(a_max=-1), "a_max"),
    ("v_max=0", dict(v_max=0), "v_max"),
    ("noise_sigma=-0.1", dict(noise_sigma=-0.1), "noise_sigma"),
    ("noise_sigma=nan", dict(noise_sigma=math.nan), "noise_sigma"),
    ("gps_sigma=-1", dict(gps_sigma=-1), "gps_sigma"),
    ("gps_rate=0", dict(gps_rate=0), "gps_rate"),
    ("gps_rate=3", dict(gps_rate=3), "gps_rate"),
    ("comm_range=-1", dict(comm_range=-1), "comm_range"),
    ("comm_delay=-0.1", dict(comm_delay=-0.1), "comm_delay"),
    ("comm_jitter=-0.1", dict(comm_jitter=-0.1), "comm_jitter"),
    ("comm_rate=0", dict(comm_rate=0), "comm_rate"),
    ("comm_timeout<delay+jitter", dict(comm_delay=0.4, comm_jitter=0.2, comm_timeout=0.5),
     "comm_timeout"),
    ("comm_capacity=0", dict(comm_capacity=0), "comm_capacity"),
    ("comm_capacity=2.5", dict(comm_capacity=2.5), "comm_capacity"),
    ("packet_loss=1.5", dict(packet_loss=1.5), "packet_loss"),
    ("packet_loss=-0.1", dict(packet_loss=-0.1), "packet_loss"),
    ("r_collision=0", dict(r_collision=0), "r_collision"),
    ("arena_shape=hex", dict(arena_shape="hex"), "arena_shape"),
    ("arena_size=0", dict(arena_size=0), "arena_size"),
    ("n_neighbors>n_agents-1", dict(n_agents=10, n_neighbors=10), "n_neighbors"),
    ("n_neighbors=-1", dict(n_neighbors=-1), "n_neighbors"),
    ("target_kind=moon", dict(target_kind="moon"), "target_kind"),
    ("path-without-waypoints", dict(target_kind="path"), "target_waypoints"),
    ("path-with-1-waypoint", dict(target_kind="path", target_waypoints=((0.0, 0.0),)),
     "target_waypoints"),
    ("w_phi=-1", dict(w_phi=-1), "w_phi"),
    ("dim=4", dict(dim=4), "dim"),
    ("comm_delay=fast", dict(comm_delay="fast"), "comm_delay"),
    ("comm_delay=True", dict(comm_delay=True), "comm_delay"),
    ("gps_sigma=False", dict(gps_sigma=False), "gps_sigma"),
]

# The ring check is done by flockenv.geometry.Arena; its message must still name the
# config parameter (arena_inner_radius), not only Arena's own argument name.
INVALID_RING = [
    pytest.param(dict(arena_shape="ring", arena_size=20.0, arena_inner_radius=30.0),
                 "arena_inner_radius", id="ring-inner>size"),
]


def _params(table):
    return [pytest.param(kw, text, id=i) for i, kw, text in table]


@pytest.mark.parametrize("overrides, text", _params(INVALID) + INVALID_RING)
def test_invalid_value_raises_naming_parameter(overrides, text):
    with pytest.raises(ValueError, match=re.escape(text)):
        make_config("flocking", **overrides)


def test_ring_inner_radius_larger_than_size_is_rejected():
    # Whatever the exact wording, the bad ring must not build, in any entry point.
    kw = dict(arena_shape="ring", arena_size=20.0, arena_inner_radius=30.0)
    with pytest.raises(ValueError, match="inner_radius"):
        make_config("flocking", **kw)
    with pytest.raises(ValueError, match="inner_radius"):
        make_config("flocking").replace(**kw)
    with pytest.raises(ValueError, match="inner_radius"):
        flockenv.parallel_env("flocking", **kw)
    assert make_config("flocking", **{**kw, "arena_inner_radius": 10.0}).arena.arena_inner_radius == 10.0


@pytest.mark.parametrize("overrides, text", _params(INVALID))
def test_invalid_value_raises_in_replace_too(overrides, text):
    cfg = make_config("flocking")
    with pytest.raises(ValueError, match=re.escape(text)):
        cfg.replace(**overrides)


@pytest.mark.parametrize("overrides, text", _params(INVALID))
def test_invalid_value_raises_in_parallel_env(overrides, text):
    with pytest.raises(ValueError) as cfg_err:
        make_config("flocking", **overrides)
    with pytest.raises(ValueError, match=re.escape(text)) as env_err:
        flockenv.parallel_env("flocking", **overrides)
    assert str(env_err.value) == str(cfg_err.value)


def test_invalid_override_of_given_config_raises_in_parallel_env():
    cfg = make_config("flocking")
    with pytest.raises(ValueError, match="comm_delay"):
        flockenv.parallel_env(config=cfg, comm_delay=-1.0)
    with pytest.raises(ValueError, match="config"):
        flockenv.parallel_env(config={"n_agents": 3})


def test_valid_edge_values_are_accepted():
    cfg = make_config("flocking", noise_sigma=0.0, gps_sigma=0.0, comm_delay=0.0, comm_jitter=0.0,
                      packet_loss=1.0, comm_range=math.inf, n_neighbors=0, dt_decision=0.01)
    assert cfg.radio.comm_range == math.inf
    assert cfg.n_neighbors == 0
    assert make_config("flocking", comm_jitter=0.4, comm_delay=0.4).radio.comm_jitter == 0.4
    # a jitter wider than the delay is allowed (sweeping comm_delay down to 0 must work)
    assert make_config("flocking", comm_jitter=0.2, comm_delay=0.0).radio.comm_delay == 0.0


@pytest.mark.parametrize("dim", [1, 3])
def test_dim_with_matching_points_builds(dim):
    cfg = make_config("flocking", dim=dim, target_position=(0.0,) * dim)
    assert cfg.physics.dim == dim and cfg.center == (0.0,) * dim


@pytest.mark.parametrize("dim", [1, 3])
def test_dim_override_alone_builds(dim):
    # dim is a documented override in [1, 3]; the scenario sets no point-valued
    # parameter, so changing dim alone should not trip over a 2-D default point.
    cfg = make_config("flocking", dim=dim)
    assert cfg.physics.dim == dim
    assert cfg.target_position == (0.0,) * dim  # the arena centre


# --- unknown keys and scenarios -----------------------------------------------


def test_unknown_override_key_names_key_and_suggests_close_match():
    with pytest.raises(ValueError, match="comm_dealy") as err:
        make_config("flocking", comm_dealy=1.0)
    assert re.search(r"did you mean[^?]*\bcomm_delay\b", str(err.value))


def test_unknown_key_in_replace():
    with pytest.raises(ValueError, match=r"n_agent\b.*did you mean[^?]*n_agents"):
        make_config("flocking").replace(n_agent=3)


def test_unknown_key_in_parallel_env():
    with pytest.raises(ValueError, match="comm_dealy"):
        flockenv.parallel_env("flocking", comm_dealy=1.0)


def test_unknown_scenario_lists_known_ones():
    with pytest.raises(ValueError, match="no-such-scenario") as err:
        make_config("no-such-scenario")
    for name in SCENARIOS:
        assert name in str(err.value)
    with pytest.raises(ValueError, match="flocking"):
        flockenv.parallel_env("no-such-scenario")


def test_unknown_scenario_suggests_close_match():
    with pytest.raises(ValueError, match="did you mean 'flocking'"):
        make_config("flockin")


# --- serialisation ------------------------------------------------------------


def _custom_config():
    return make_config("flocking", n_agents=6, arena_shape="circle", arena_size=80.0,
                       arena_center=(5.0, -5.0), obstacle_circles=(((20.0, 0.0), 4.0),),
                       packet_loss=0.3, packet_loss_distance=40.0, n_neighbors=3,
                       target_kind="point", target_position=(10.0, 10.0), phi_radius=30.0)


@pytest.mark.parametrize("scenario", SCENARIOS + ["custom"])
def test_to_dict_is_json_serialisable(scenario):
    cfg = _custom_config() if scenario == "custom" else make_config(scenario)
    d = cfg.to_dict()
    text = json.dumps(d)
    back = json.loads(text)
    assert back["scenario"] == cfg.scenario
    assert back["n_agents"] == cfg.n_agents
    assert back["radio"]["comm_delay"] == cfg.radio.comm_delay
    assert set(back) >= {"physics", "gps", "radio", "arena", "target", "task", "init", "reward",
                         "obs"}


@pytest.mark.parametrize("scenario", SCENARIOS + ["custom"])
def test_flat_round_trips(scenario):
    cfg = _custom_config() if scenario == "custom" else make_config(scenario)
    flat = cfg.flat()
    assert FlockConfig().replace(**flat) == cfg
    without_name = {k: v for k, v in flat.items() if k != "scenario"}
    assert FlockConfig(scenario=cfg.scenario).replace(**without_name) == cfg


def test_flat_round_trips_through_json():
    cfg = _custom_config()
    flat = json.loads(json.dumps(cfg.flat()))  # tuples become lists
    assert FlockConfig().replace(**flat) == cfg


def test_r0_schedule_steps_and_is_observed():
    cfg = make_config("tracking", r0=7.0, r0_schedule=((60.0, 17.0), (120.0, 7.0)))
    assert cfg.task.r0_at([0.0, 59.9, 60.0, 119.0, 130.0]).tolist() == [7.0, 7.0, 17.0, 17.0, 7.0]
    env = flockenv.parallel_env(config=cfg.replace(max_seconds=61.0))
    env.reset(seed=0)
    for _ in range(300):
        obs, *_ = env.step({a: np.zeros(2) for a in env.agents})
    assert obs["drone_0"][env.obs_layout["r0"]][0] * 25.0 == pytest.approx(17.0)
    assert "r0" not in flockenv.parallel_env("tracking").obs_layout


@pytest.mark.parametrize("bad", [((10.0, -1.0),), ((20.0, 5.0), (10.0, 6.0)), (("a", 1),), 5])
def test_bad_r0_schedule_is_rejected(bad):
    with pytest.raises(ValueError, match="r0_schedule"):
        make_config("tracking", r0_schedule=bad)


def test_message_timeout_follows_the_delay_unless_set():
    assert make_config("flocking").radio.timeout == 2.0
    assert make_config("flocking", comm_delay=2.0).radio.timeout == pytest.approx(3.2)
    assert make_config("flocking", comm_delay=2.0, comm_timeout=5.0).radio.timeout == 5.0


# --- every parameter against values of the wrong kind ------------------------


def _every_parameter() -> dict:
    """``(scenario, name) -> metadata`` of every parameter that has a range: the core
    config's fields (checked on the flocking scenario) and each scenario's own."""
    from flockenv.config import SECTIONS
    from flockenv.scenarios import param_specs

    out = {("flocking", f.name): f.metadata for cls in (FlockConfig, *SECTIONS.values())
           for f in dataclasses.fields(cls) if f.metadata}
    out.update({(s, k): m for s in list_scenarios() for k, m in param_specs(s).items()})
    return out


PARAMETERS = _every_parameter()
NUMERIC = sorted(k for k, m in PARAMETERS.items() if m["kind"] in ("int", "float"))
CHOICE = sorted(k for k, m in PARAMETERS.items() if m["kind"] == "str")

#: values of the wrong type for a field of each kind (None only where it is not optional)
WRONG = {"float": [[1.0], {"a": 1.0}, True, np.bool_(False), "1", np.array([1.0]), 1j],
         "int": [[1], {"a": 1}, True, "1", np.array([1]), 2.5],
         "bool": [[True], {"a": True}, "True", 1, 0.0, np.array([True])],
         "str": [["none"], {"none": 1}, 1, True, b"none"],
         "tuple": [5, "ab", {"a": 1}, True, 1.5]}


def _refused(scenario: str, name: str, value, match: str | None = None) -> str:
    """The message ``value`` for ``name`` is refused with; the scenario's config is unchanged."""
    cfg = make_config(scenario)
    before = cfg.flat()
    with pytest.raises(ValueError, match=match or rf"\b{re.escape(name)}\b") as e:
        cfg.replace(**{name: value})
    assert cfg.flat() == before and make_config(scenario).flat() == before
    return str(e.value)


def test_the_tables_below_cover_every_kind_of_parameter():
    assert len(NUMERIC) >= 50 and len(CHOICE) >= 4
    assert ("predator", "predator_speed") in NUMERIC
    assert {m["kind"] for m in PARAMETERS.values()} == set(WRONG)


@pytest.mark.parametrize("value", [10**400, -(10**400), 10**5000],
                         ids=["1e400", "-1e400", "1e5000"])
@pytest.mark.parametrize("scenario, name", NUMERIC, ids=[n for _, n in NUMERIC])
def test_an_integer_beyond_float_range_is_refused_by_name(scenario, name, value):
    message = _refused(scenario, name, value)
    assert "must be" in message and len(message) < 300
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        make_config(scenario, **{name: value})


@pytest.mark.parametrize("scenario, name", CHOICE, ids=[n for _, n in CHOICE])
def test_an_array_for_a_choice_is_refused_naming_the_choices(scenario, name):
    choices = PARAMETERS[scenario, name]["choices"]
    for value in (np.array([choices[0]]), np.array(choices), np.array(choices[0])):
        message = _refused(scenario, name, value)
        assert all(repr(c) in message for c in choices), message
    value = make_config(scenario, **{name: np.str_(choices[0])}).flat()[name]
    assert value == choices[0] and type(value) is str


WRONG_TYPE_CASES = [(s, n, v) for (s, n), m in sorted(PARAMETERS.items(), key=lambda kv: kv[0])
                    for v in WRONG[m["kind"]] + ([] if m["optional"] else [None])]


@pytest.mark.parametrize("scenario, name, value", WRONG_TYPE_CASES,
                         ids=[f"{n}={type(v).__name__}" for _, n, v in WRONG_TYPE_CASES])
def test_a_value_of_the_wrong_type_is_refused_by_name(scenario, name, value):
    _refused(scenario, name, value)


#: entries of the wrong kind inside the structured fields: strings, bools and integers
#: beyond float range where numbers belong, an array where a name belongs
BAD_ENTRIES = [
    ("arena_center", ("1", "2")), ("arena_center", (True, False)), ("arena_center", (10**400, 0)),
    ("init_center", ("1", "2")), ("init_center", (10**400, 0)),
    ("target_position", ("a", "b")), ("target_position", (0, 10**400)),
    ("target_waypoints", (("1", 0), (1, 2))), ("target_waypoints", ((10**400, 0), (1, 2))),
    ("obstacle_circles", (((0, 0), "3"),)), ("obstacle_circles", (((0, 0), True),)),
    ("obstacle_circles", (((0, 0), 10**400),)), ("obstacle_circles", ((("a", 0), 3),)),
    ("obstacle_polygons", ((("1", 0), (10, 0), (0, 10)),)),
    ("obstacle_polygons", (((10**400, 0), (10, 0), (0, 10)),)),
    ("r0_schedule", (("1", 5.0),)), ("r0_schedule", ((1.0, True),)),
    ("r0_schedule", ((10**400, 5.0),)),
    ("r0_range", ("1", 5)), ("r0_range", (True, 5)), ("r0_range", (1, 10**400)),
    ("v_flock_range", ("0", 1)), ("v_flock_range", (0, 10**400)),
    ("faults", ((0, "lost", "1"),)), ("faults", ((0, "lost", True),)),
    ("faults", ((0, "lost", 10**400),)), ("faults", ((0, "radio_off", 1.0, 10**400),)),
    ("faults", ((0, np.array(["lost"]), 1.0),)),
    ("faults", ((0, np.array(["lost", "gps_jump"]), 1.0),)),
]


@pytest.mark.parametrize("name, value", BAD_ENTRIES,
                         ids=[f"{n}-{i}" for i, (n, _) in enumerate(BAD_ENTRIES)])
def test_an_entry_of_the_wrong_kind_in_a_structured_field_is_refused_by_name(name, value):
    _refused("flocking", name, value, match=rf"\b{name}")


def test_a_field_added_after_the_published_suites_is_recorded_only_off_its_default():
    from flockenv.config import make_config

    assert "w_spacing" not in make_config("flocking").to_dict()["reward"]
    assert make_config("flocking", w_spacing=0.5).to_dict()["reward"]["w_spacing"] == 0.5
    assert make_config("flocking", w_spacing=0.5) != make_config("flocking")


def test_station_radius_is_the_commanded_shape_s_reach():
    from flockenv.config import packing_radius, station_radius

    assert station_radius(8.0, 10, "line") == pytest.approx(36.0)
    assert station_radius(7.0, 9, "ring") == pytest.approx(7.0 / (2 * math.sin(math.pi / 9)))
    assert station_radius(7.0, 9, "grid") == packing_radius(7.0, 9) == station_radius(7.0, 9)
    assert station_radius(7.0, 1, "ring") == packing_radius(7.0, 1)   # no ring of one
    np.testing.assert_allclose(station_radius(np.array([6.0, 12.0]), 5, "line"), [12.0, 24.0])
    assert flockenv.make_config("fig6-line").target_radius == pytest.approx(4 * 7.0)
