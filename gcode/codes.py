"""Named G-code constants, as LinuxCNC's ``interp_internal.hh`` names them: G codes ×10 as
integers (``G_61_1`` is 611: a G word's value ×10, rounded), M codes, the modal groups,
and the numbered parameters the interpreter keeps (``#5220`` is ``P_COORD_SYSTEM``)."""
from __future__ import annotations

from enum import IntEnum

# G codes ×10
G_0, G_1, G_2, G_3, G_4 = 0, 10, 20, 30, 40
G_10 = 100
G_17, G_18, G_19 = 170, 180, 190
G_20, G_21 = 200, 210
G_28, G_28_1, G_30, G_30_1 = 280, 281, 300, 301
G_40 = 400
G_41, G_41_1, G_42, G_42_1 = 410, 411, 420, 421  # cutter compensation left, right (.1: D is
# the diameter)
G_43, G_43_1, G_43_2, G_49 = 430, 431, 432, 490
G_52, G_53 = 520, 530  # local offset (LinuxCNC: the G92 offset set directly), machine coordinates
G_54, G_55, G_56, G_57, G_58, G_59, G_59_1, G_59_2, G_59_3 = (
    540, 550, 560, 570, 580, 590, 591, 592, 593)
G_61, G_61_1, G_64 = 610, 611, 640
G_73 = 730  # canned cycles: chip-break drilling; G81 drilling, G82 with a dwell,
G_81, G_82, G_83, G_85, G_89 = 810, 820, 830, 850, 890  # G83 peck, G85 and G89 boring
G_74, G_84, G_86 = 740, 840, 860  # tapping left and right hand; boring, spindle stopped out
G_87 = 870  # back boring (the spindle oriented to pass the hole)
G_88 = 880  # boring with a manual retract (the program stops at the bottom)
G_80 = 800
G_90, G_91, G_90_1, G_91_1 = 900, 910, 901, 911
G_92, G_92_1, G_92_2, G_92_3 = 920, 921, 922, 923
G_93, G_94 = 930, 940
G_97 = 970
G_98, G_99 = 980, 990

# M codes
M_0, M_1, M_2, M_30 = 0, 1, 2, 30
M_3, M_4, M_5, M_6 = 3, 4, 5, 6
M_19 = 19  # spindle orientation (group 7, with M3/M4/M5)
M_7, M_8, M_9 = 7, 8, 9
M_48, M_49 = 48, 49
M_61 = 61  # set the current tool without a change (group 6, with M6)
M_98, M_99 = 98, 99  # Fanuc subprograms: call O<P> L times, return


class GGroup(IntEnum):
    """The G codes' modal groups (RS274/NGC 3 §3.4; group 0 is non-modal)."""
    NON_MODAL = 0
    MOTION = 1
    PLANE = 2
    DISTANCE = 3
    ARC_DISTANCE = 4
    FEED_MODE = 5
    UNITS = 6
    CUTTER_COMP = 7
    TOOL_LENGTH = 8
    RETURN_MODE = 10
    COORD_SYSTEM = 12
    PATH_CONTROL = 13
    SPINDLE_MODE = 14


class MGroup(IntEnum):
    """The M codes' modal groups."""
    STOPPING = 4
    TOOL_CHANGE = 6
    SPINDLE = 7
    COOLANT = 8
    OVERRIDES = 9
    SUBPROGRAM = 10  # M98/M99 (LinuxCNC's Fanuc-style subprograms)


# numbered parameters (LinuxCNC's: an axis's is the base + 0 for X, 1 for Y, 2 for Z)
P_G28 = 5161  # the G28 position, 5161-5169
P_G30 = 5181  # the G30 position, 5181-5189
P_G92_ON = 5210  # 1 while a G92 offset is applied
P_G92 = 5211  # the G92 offsets, 5211-5219
P_COORD_SYSTEM = 5220  # the work coordinate system in use: 1 (G54) … 9 (G59.3)
P_G54 = 5221  # G54's offsets, 5221-5229; each next system 20 further (G59.3 at 5381)
P_SYSTEM_STRIDE = 20
PARAMETERS = 5602  # LinuxCNC's RS274NGC_MAX_PARAMETERS: #0 … #5601


P_TOOL = 5400  # the current tool's table entry, read-only: 5400 its number, 5401-5409
# its offsets X … W, 5410 its diameter, 5411/5412 front/back angle, 5413 orientation
P_POSITION = 5420  # the current position, 5420-5428: program coordinates and units
# (read-only); the other position parameters are in machine units (mm), as LinuxCNC
# keeps them in its machine's
def system_offset(system: int, axis: int) -> int:
    """The parameter holding work system ``system``'s (1 = G54 … 9 = G59.3) offset on ``axis``."""
    return P_G54 + P_SYSTEM_STRIDE * (system - 1) + axis


SYSTEM_NAMES = ("G54", "G55", "G56", "G57", "G58", "G59", "G59.1", "G59.2", "G59.3")


def system_name(system: int) -> str:
    """The G code of work system ``system`` (1 … 9)."""
    return SYSTEM_NAMES[system - 1]


def system_code(system: int) -> int:
    """The G code (×10) of work system ``system`` (1 … 9): G54 540 … G59.3 593."""
    return G_54 + 10 * (system - 1) if system <= 6 else G_59_1 + (system - 7)


def system_number(code: int) -> int:
    """The work system a G54…G59.3 code (×10) selects: 1 … 9."""
    return (code - G_54) // 10 + 1 if code < G_59_1 else code - (G_59_1 - 7)
