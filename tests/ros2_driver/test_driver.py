"""The ros2_control driver against the stand-in robot through a loopback router, all in this
process (the daemon's runs with the robot and the router in their own processes are in
test_daemon_ros2.py): joint states matched by name, commands in the controller's order, zeros
at activation, deactivation and every fault, and the configuration errors, each naming its key.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.ros2_control import Ros2ControlDriver
from drivers.ros2_control.robot import GRIPPER, StandInRobot
from drivers.ros2_control.router import router_config
from hal import ArmInfo, CommunicationTimeout, DriverConfigError, DriverFault, LimitFault, Lifecycle
from helpers.net import free_port, wait_for

pytest.importorskip("xxhash", reason="xxhash (extra ros2) not installed")

NAMES = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
ARM = ArmInfo("pa10", NAMES, np.full(7, -3.0), np.full(7, 3.0), np.array([1, 1, 1, 1, 2, 2, 2.0]))
Q0 = np.linspace(-0.3, 0.6, 7)


@pytest.fixture(scope="module")
def router():
    import zenoh

    ep = f"tcp/127.0.0.1:{free_port()}"
    session = zenoh.open(router_config(ep))
    yield ep
    session.close()


@pytest.fixture
def robot(router):
    bots = []

    def make(joints=NAMES, **kw):
        bot = StandInRobot(joints, np.full(len(joints), -3.0), np.full(len(joints), 3.0),
                           Q0[:len(joints)], router=router, **kw)
        bot.start()
        bots.append(bot)
        return bot
    yield make
    for b in bots:
        b.close()


@pytest.fixture
def driver(router):
    made = []

    def make(**config):
        d = Ros2ControlDriver(ARM, {"router": router, "configure_timeout_s": 2.0, **config})
        made.append(d)
        return d
    yield make
    for d in made:
        d.shutdown()


def last_command(bot):
    return bot.commands[-1][1] if bot.commands else None


def moving(bot, d, speed: float):
    """``d`` configured, active and commanding ``speed`` on every joint, which ``bot`` took."""
    d.configure()
    d.activate()
    d.write(np.full(7, speed))
    assert wait_for(lambda: last_command(bot) is not None and last_command(bot).any(), 2)


# -- joint states by name, commands in the controller's order ------------------------------------
def test_states_are_matched_by_name_and_commands_follow_the_controller_order(robot, driver):
    order = ["W2", "gripper_finger_joint", "S1", "S2", "S3", "E1", "E2", "W1"]  # one extra joint
    bot = robot(command_joints=order[:1] + order[2:], time_constant_s=0.005)  # the robot's controller
    assert bot.order[2] == GRIPPER and bot.order[0] == "W2"  # its own order, the gripper among them
    d = driver(command_joints=order[:1] + order[2:])
    d.configure()
    np.testing.assert_allclose(d.read().q_rad, Q0, atol=1e-12)
    d.activate()
    assert wait_for(lambda: bot.commands, 2) and not last_command(bot).any()  # zeros first
    cmd = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7])
    d.write(cmd)
    assert wait_for(lambda: len(bot.commands) >= 2, 2)
    # the controller's order: W2 first, then S1 .. W1
    np.testing.assert_allclose(last_command(bot), np.r_[cmd[6], cmd[:6]])
    time.sleep(0.2)
    st = d.read()
    np.testing.assert_allclose(st.qdot_rad_s, cmd, atol=1e-6)  # the robot's own velocities
    assert np.all(np.sign(st.q_rad - Q0) == np.sign(cmd))


def test_an_extra_controller_joint_is_sent_zero(robot, driver):
    joints = list(NAMES) + [GRIPPER]  # a controller that also drives the gripper
    bot = robot(command_joints=joints)
    d = driver(command_joints=joints)
    d.configure()
    d.activate()
    d.write(np.full(7, 0.25))
    assert wait_for(lambda: len(bot.commands) >= 2, 2)
    np.testing.assert_allclose(last_command(bot), [0.25] * 7 + [0.0])
    assert bot.malformed == 0


def test_velocities_from_positions_when_the_robot_sends_none(robot, driver, monkeypatch):
    import ros2_zenoh as R
    import drivers.ros2_control.robot as standin

    real = R.cdr_joint_state
    monkeypatch.setattr(standin.R, "cdr_joint_state",
                        lambda stamp, frame, names, q, v: real(stamp, frame, names, q))
    bot = robot(time_constant_s=0.001)
    d = driver()
    d.configure()
    d.activate()
    d.write(np.full(7, 0.5))
    assert wait_for(lambda: bot.commands and len(bot.commands) >= 2, 2)
    time.sleep(0.2)
    np.testing.assert_allclose(d.read().qdot_rad_s, 0.5, atol=0.05)


# -- zeros: deactivation, stale state, a limit -----------------------------------------------------
def test_deactivate_and_shutdown_send_zeros(robot, driver):
    bot = robot()
    d = driver()
    moving(bot, d, 0.3)
    d.deactivate()
    assert wait_for(lambda: not last_command(bot).any(), 2)
    n = len(bot.commands)
    d.activate()
    d.write(np.full(7, 0.3))
    assert wait_for(lambda: len(bot.commands) >= n + 2 and last_command(bot).any(), 2)
    d.shutdown()
    assert wait_for(lambda: not last_command(bot).any(), 2)


def test_a_stale_state_is_a_fault_that_sends_zeros_first(robot, driver):
    bot = robot()
    d = driver(state_timeout_s=0.1)
    moving(bot, d, 0.4)
    bot.mute()
    time.sleep(0.25)
    with pytest.raises(CommunicationTimeout, match=r"joint state on /joint_states is 0\.\d+ s old"):
        d.read()
    assert d.state is Lifecycle.ERROR
    assert wait_for(lambda: not last_command(bot).any(), 2)  # the controller holds zeros now
    st = d.read()  # in ERROR: the last state, with the fault
    assert st.state is Lifecycle.ERROR and "s old (state_timeout_s = 0.1 s)" in st.faults[0]


def test_a_command_over_the_limit_faults_and_sends_zeros(robot, driver):
    bot = robot()
    d = driver()
    moving(bot, d, 0.5)
    with pytest.raises(LimitFault, match="joint S2: command 1.200 rad/s above its limit 1 rad/s"):
        d.write(np.array([0.5, 1.2, 0, 0, 0, 0, 0]))
    assert wait_for(lambda: not last_command(bot).any(), 2)
    with pytest.raises(DriverFault):
        d.write(np.zeros(7))  # ERROR: nothing moves it again


def test_a_command_just_over_the_limit_is_clamped(robot, driver):
    bot = robot()
    d = driver()
    d.configure()
    d.activate()
    d.write(np.array([1.04, 0, 0, 0, -2.08, 0, 0]))
    assert wait_for(lambda: len(bot.commands) >= 2, 2)
    np.testing.assert_allclose(last_command(bot), [1, 0, 0, 0, -2, 0, 0])


# -- configure --------------------------------------------------------------------------------------
def test_configure_names_the_joints_the_robot_never_lists(robot, driver):
    robot(joints=("S1", "S2", "S3", "E1", "E2", "W1"))  # no W2
    d = driver(configure_timeout_s=0.5)
    with pytest.raises(DriverConfigError, match=r"never list the arm joint\(s\) W2 \(they list: "
                       r"W1, E2, gripper_finger_joint, E1, S3, S2, S1\)"):
        d.configure()


def test_configure_without_a_robot_says_what_it_waited_for(driver):
    d = driver(configure_timeout_s=0.3, domain_id=9)
    with pytest.raises(CommunicationTimeout, match=r"no sensor_msgs/msg/JointState on "
                       r"/joint_states \(domain 9\) through the router at tcp/127.0.0.1:\d+ within "
                       r"configure_timeout_s = 0.3 s"):
        d.configure()


def test_configure_without_a_router_says_so():
    d = Ros2ControlDriver(ARM, {"router": f"tcp/127.0.0.1:{free_port()}"})
    with pytest.raises(CommunicationTimeout, match=r"the router at tcp/127.0.0.1:\d+ "
                       r"\(driver.config.router\) did not answer"):
        d.configure()
    d.shutdown()


@pytest.mark.parametrize("config,key,why", [
    ({"router": "tcp/192.168.1.5:7447"}, "router", "is not on the loopback"),
    ({"router": "tcp/0.0.0.0:7447"}, "router", "is not on the loopback"),
    ({"router": "udp/127.0.0.1:7447"}, "router", "is not tcp/HOST:PORT"),
    ({"router": "tcp/example.com:7447"}, "router", "is not on the loopback"),
    ({"router": "tcp/127.0.0.1:0"}, "router", "has no valid port"),
    ({"joint_states_topic": "joint_states"}, "joint_states_topic", "not a fully qualified ROS topic"),
    ({"command_topic": "/forward_velocity_controller//commands"}, "command_topic", "not a fully"),
    ({"command_topic": "/3d/commands"}, "command_topic", "no token starting with a digit"),
    ({"command_topic": "/cmd-vel"}, "command_topic", "not a fully qualified"),
    ({"domain_id": 233}, "domain_id", "233"),
    ({"state_timeout_s": 0}, "state_timeout_s", "0"),
    ({"command_joints": ["S1", "S2"]}, "command_joints", "arm joint(s) S3, E1, E2, W1, W2 missing"),
    ({"command_joints": list(NAMES) + ["S1"]}, "command_joints", "S1 listed twice"),
    ({"node_name": "9lives"}, "node_name", "'9lives'"),
])
def test_bad_config_is_one_line_naming_the_key(config, key, why):
    with pytest.raises(DriverConfigError) as e:
        Ros2ControlDriver(ARM, config)
    text = str(e.value)
    assert f"]: {key}: " in text and why in text and "(allowed: " in text, text
    assert "\n" not in text


def test_an_unknown_key_lists_the_allowed_ones():
    with pytest.raises(DriverConfigError, match=r"unknown config key\(s\) routr \(allowed: router, "
                       r"domain_id, joint_states_topic"):
        Ros2ControlDriver(ARM, {"routr": "tcp/127.0.0.1:7447"})


def test_found_by_its_entry_point():
    from hal import ArmDriver, load_driver

    assert load_driver("ros2_control", ArmDriver) is Ros2ControlDriver
