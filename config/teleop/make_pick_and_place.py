#!/usr/bin/env python3
"""Writes pick_and_place.csv (a controller trace) and pick_and_place_targets.csv (where the tool
must be, and when) for the paper's Teleop trial (§6): from Franka's ready pose, pick three balls
(red, yellow, blue) from a table and drop each into a bowl.

The trace is what a tracked VR controller reports in Unreal's world frame U (left-handed, x forward,
y right, z up, cm; FQuat x, y, z, w) with its two buttons. Motion between waypoints follows a
minimum-jerk profile (the classic model of human point-to-point reaching), sampled at 10 Hz; the
operator holds still at each ball and over the bowl until the arm has settled, then presses the
gripper button. After the first drop the operator re-clutches (releases button 1, brings the hand
back, presses again), as one does to overcome the controller's range.

Mapping assumed (Teleoperator defaults): the robot base at the map origin facing the viewer's
forward, so a controller displacement (dx, dy, dz) in U moves the tool by (dx, -dy, dz)/100 m in the
base frame; motion scale 1. The tool starts at the TCP of the ready pose.

Run from this directory: python3 make_pick_and_place.py
"""
import math

READY_TCP = (0.306891, 0.0, 0.486882)      # FK of [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4], Franka Hand TCP
BALL_Z = 0.033                              # tennis-ball centre on a table at base z = 0
BALLS = [("red_ball", (0.45, 0.20)), ("yellow_ball", (0.55, 0.00)), ("blue_ball", (0.45, -0.20))]
BOWL_DROP = (0.30, 0.42, 0.15)              # above the bowl's centre
SETTLE_S = 8.0                              # hold still before pressing the gripper button (the arm
                                            # follows with time constant 1/Kp = 1.7 s: 8 s leave < 1%)
PRESS_S = 0.2                               # a button press
GRIP_WAIT_S = 1.2                           # fingers close/open at 0.1 m/s (0.8 s for 80 mm)
RATE_HZ = 10.0

CONTROLLER_START_U = (35.0, 12.0, 105.0)   # where the hand is at the start, cm


def quat_from_yaw_pitch(yaw_deg, pitch_deg):
    """FQuat of yaw about z then pitch about y (as an Unreal rotator would compose them)."""
    cy, sy = math.cos(math.radians(yaw_deg) / 2), math.sin(math.radians(yaw_deg) / 2)
    cp, sp = math.cos(math.radians(pitch_deg) / 2), math.sin(math.radians(pitch_deg) / 2)
    # q = q_yaw(z) * q_pitch(y)
    w = cy * cp
    x = -sy * sp
    y = cy * sp
    z = sy * cp
    return (x, y, z, w)


class Trace:
    def __init__(self):
        self.t = 0.0
        self.ctrl = list(CONTROLLER_START_U)
        self.yaw = 10.0
        self.pitch = -25.0
        self.engage = 0
        self.gripper = 0
        self.rows = []
        self.targets = []
        self.tool = list(READY_TCP)         # where the tool is meant to be
        self.emit()

    def emit(self):
        q = quat_from_yaw_pitch(self.yaw, self.pitch)
        row = (self.t, *self.ctrl, *q, self.engage, self.gripper)
        if self.rows and abs(self.rows[-1][0] - self.t) < 1e-9:
            self.rows[-1] = row
        else:
            self.rows.append(row)

    def wait(self, seconds):
        self.t += seconds
        self.emit()

    def move_controller(self, delta_u_cm, seconds, dyaw=0.0):
        start, yaw0 = list(self.ctrl), self.yaw
        n = max(1, int(round(seconds * RATE_HZ)))
        t0 = self.t
        for k in range(1, n + 1):
            tau = k / n
            s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # minimum jerk
            self.ctrl = [start[i] + s * delta_u_cm[i] for i in range(3)]
            self.yaw = yaw0 + s * dyaw
            self.t = t0 + tau * seconds
            self.emit()

    def move_tool_to(self, target_base_m, seconds, dyaw=0.0):
        d = [target_base_m[i] - self.tool[i] for i in range(3)]
        self.move_controller((100 * d[0], -100 * d[1], 100 * d[2]), seconds, dyaw)
        self.tool = list(target_base_m)

    def press(self, button):
        setattr(self, button, 1)
        self.emit()
        self.t += PRESS_S
        self.emit()
        setattr(self, button, 0)
        self.emit()

    def target(self, name, position):
        self.targets.append((name, self.t, position))


def build():
    tr = Trace()
    tr.wait(1.0)
    tr.engage = 1                           # button 1 held from here on (clutch engaged)
    tr.emit()
    tr.wait(0.5)
    for i, (name, (x, y)) in enumerate(BALLS):
        ball = (x, y, BALL_Z)
        tr.move_tool_to((x, y, BALL_Z + 0.12), 3.0, dyaw=-20.0 if i > 0 else 0.0)
        tr.move_tool_to(ball, 2.0)
        tr.wait(SETTLE_S)
        tr.target(name, ball)
        tr.press("gripper")                 # close on the ball
        tr.wait(GRIP_WAIT_S)
        tr.move_tool_to((x, y, BALL_Z + 0.15), 2.0)
        tr.move_tool_to(BOWL_DROP, 4.0, dyaw=20.0)
        tr.wait(SETTLE_S)
        tr.target("bowl_" + name.split("_")[0], BOWL_DROP)
        tr.press("gripper")                 # open over the bowl
        tr.wait(GRIP_WAIT_S)
        if i == 0:                          # re-clutch: release, bring the hand back, engage again
            tr.engage = 0
            tr.emit()
            tr.move_controller((-15.0, -8.0, -10.0), 1.5)
            tr.wait(0.5)
            tr.engage = 1
            tr.emit()
            tr.wait(0.5)
    tr.move_tool_to(READY_TCP, 3.0, dyaw=-20.0)
    tr.wait(SETTLE_S)
    tr.target("home", READY_TCP)
    tr.engage = 0
    tr.emit()
    tr.wait(1.0)
    return tr


def main():
    tr = build()
    with open("pick_and_place.csv", "w") as f:
        f.write("# Fovea controller trace: pick-and-place (paper §6, Teleop trial), generated by\n")
        f.write("# make_pick_and_place.py (see its docstring). Unreal world frame U: left-handed, x forward,\n")
        f.write("# y right, z up, centimetres; orientation as FQuat (qx, qy, qz, qw). engage = button 1 (clutch,\n")
        f.write("# held), gripper = button 2 (a press toggles). Targets: pick_and_place_targets.csv.\n")
        f.write("time_s,x_cm,y_cm,z_cm,qx,qy,qz,qw,engage,gripper\n")
        for r in tr.rows:
            f.write("%.3f,%.3f,%.3f,%.3f,%.6f,%.6f,%.6f,%.6f,%d,%d\n" % r)
    with open("pick_and_place_targets.csv", "w") as f:
        f.write("# Where the tool (Franka Hand TCP) must be when the operator presses the gripper button,\n")
        f.write("# robot base frame, metres; time_s is trace time. Balls on a table at z = 0 (tennis balls,\n")
        f.write("# centre 0.033 m up), drop point 0.15 m above the bowl. Written by make_pick_and_place.py.\n")
        f.write("name,time_s,x_m,y_m,z_m\n")
        for name, t, p in tr.targets:
            f.write("%s,%.3f,%.4f,%.4f,%.4f\n" % (name, t, *p))
    print("%d samples, %.1f s, %d targets" % (len(tr.rows), tr.t, len(tr.targets)))


if __name__ == "__main__":
    main()
