#!/usr/bin/env python3
"""Writes the reference drive v2's schematic (KiCad 6, s-expression version 20211123)
from the netlist below: ipmc-drive.kicad_sch and ipmc-drive.kicad_pro, and the symbols as a
library (ipmc-drive.kicad_sym, with the project's sym-lib-table) for KiCad's ERC.

Standard library only. Every part is a symbol whose pins carry local net labels at
their ends (no drawn wires); unused pins carry a no-connect flag. The symbols are
drawn here and embedded in lib_symbols, so the file needs no library. The layout is
a plain grid, one block per function. UUIDs are derived from the names, so the
output is the same from one run to the next.

    python3 hardware/kicad/gen_schematic.py        (re)writes the two files
    python3 hardware/kicad/check_schematic.py      checks them (BOM, pin map, SPICE)

Net names are the ones hardware/README.md and the SPICE decks use (the decks in
lower case: +5V is v5, +6V p6v, -6V n6v, +3V0 p3v0, +4V096 p4v096, ARM_J arm).
"""

import json
import os
import uuid

HERE = os.path.dirname(os.path.abspath(__file__))
LIB = "ipmc-drive"
NS = uuid.UUID("6b1f3c4e-9a51-4b7e-8a35-2f0d7e3b9c11")

# ---------------------------------------------------------------- symbols
# Each symbol: reference prefix, body kind, pins [(number, name)], and for boxes the
# side of each pin. Two-pin parts are drawn horizontally (pin 1 left, pin 2 right).

TWO_PIN = {
    # name: (prefix, body, pin 1 name, pin 2 name)
    "R": ("R", "R", "~", "~"),
    "C": ("C", "C", "~", "~"),
    "CP": ("C", "CP", "+", "-"),
    "D": ("D", "D", "K", "A"),
    "D_Zener": ("D", "Z", "K", "A"),
    "D_TVS": ("D", "TVS", "A1", "A2"),
    "Fuse": ("F", "F", "~", "~"),
    "Jumper": ("JP", "JP", "~", "~"),
}

BOXES = {
    # name: (prefix, [left pins (number, name)], [right pins (number, name)])
    "Arduino_Uno_R3": ("J", [("1", "D0"), ("2", "D1"), ("3", "D2"), ("4", "D3"), ("5", "D4"), ("6", "D5"),
                             ("7", "D6"), ("8", "D7"), ("9", "D8"), ("10", "D9"), ("11", "D10"), ("12", "D11"),
                             ("13", "D12"), ("14", "D13"), ("15", "AREF"), ("16", "SDA"), ("17", "SCL")],
                       [("18", "A0"), ("19", "A1"), ("20", "A2"), ("21", "A3"), ("22", "A4"), ("23", "A5"),
                        ("24", "IOREF"), ("25", "RESET"), ("26", "3V3"), ("27", "5V"), ("28", "GND1"),
                        ("29", "GND2"), ("30", "GND3"), ("31", "VIN")]),
    "Conn_2": ("J", [("1", "1"), ("2", "2")], []),
    "Conn_3": ("J", [("1", "1"), ("2", "2"), ("3", "3")], []),
    "74LVC125A": ("U", [("1", "1OE"), ("2", "1A"), ("4", "2OE"), ("5", "2A"), ("10", "3OE"), ("9", "3A"),
                        ("13", "4OE"), ("12", "4A"), ("7", "GND")],
                  [("14", "VCC"), ("3", "1Y"), ("6", "2Y"), ("8", "3Y"), ("11", "4Y")]),
    "MCP4921": ("U", [("1", "VDD"), ("6", "VREFA"), ("2", "~CS"), ("3", "SCK"), ("4", "SDI"), ("5", "~LDAC")],
                [("8", "VOUTA"), ("7", "AVSS")]),
    "OPA2333": ("U", [("3", "+INA"), ("2", "-INA"), ("5", "+INB"), ("6", "-INB")],
                [("8", "V+"), ("1", "OUTA"), ("7", "OUTB"), ("4", "V-")]),
    "74LVC1G04": ("U", [("2", "A"), ("1", "NC")], [("5", "VCC"), ("4", "Y"), ("3", "GND")]),
    "PC817": ("U", [("1", "A"), ("2", "K")], [("4", "C"), ("3", "E")]),
    "INA826": ("U", [("4", "+IN"), ("1", "-IN"), ("2", "RG1"), ("3", "RG2"), ("6", "REF")],
               [("8", "+VS"), ("7", "VOUT"), ("5", "-VS")]),
    "REF30xx": ("U", [("1", "IN")], [("2", "OUT"), ("3", "GND")]),
    # OPA548T pin numbers: check against TI SBOS070 before a layout (README, unfinished)
    "OPA548": ("U", [("2", "+IN"), ("1", "-IN"), ("7", "E/S"), ("5", "ILIM")],
               [("4", "V+"), ("6", "OUT"), ("3", "V-")]),
    "MCP3208": ("U", [("1", "CH0"), ("2", "CH1"), ("3", "CH2"), ("4", "CH3"), ("5", "CH4"), ("6", "CH5"),
                      ("7", "CH6"), ("8", "CH7")],
                [("16", "VDD"), ("15", "VREF"), ("10", "~CS"), ("13", "CLK"), ("11", "DIN"), ("12", "DOUT"),
                 ("14", "AGND"), ("9", "DGND")]),
    "LM317": ("U", [("3", "IN")], [("2", "OUT"), ("1", "ADJ")]),
    "LM337": ("U", [("2", "IN")], [("3", "OUT"), ("1", "ADJ")]),
    "BSS138": ("Q", [("1", "G")], [("3", "D"), ("2", "S")]),
    "BAT54S": ("D", [("1", "A1"), ("3", "K1A2")], [("2", "K2")]),
    # TQ2-5V pin numbers: check against the Panasonic TQ datasheet before a layout
    "Relay_DPDT": ("K", [("1", "COIL+"), ("10", "COIL-")],
                   [("3", "COM1"), ("4", "NO1"), ("2", "NC1"), ("8", "COM2"), ("7", "NO2"), ("9", "NC2")]),
    "Mechanical": ("H", [], []),
}

# ---------------------------------------------------------------- the netlist
# (reference, symbol, value, {pin number: net}); pins left out are not connected.
# Blocks are the schematic's areas, in reading order.

BLOCKS = [
    ("MCU: the Arduino Uno R3 (pin map: hardware/README.md)", [
        ("J1", "Arduino_Uno_R3", "Arduino_Uno_R3", {
            "1": "HOST_RXD", "2": "HOST_TXD", "5": "ADC_CS", "6": "ADC_CLK", "7": "ADC_DIN", "8": "ADC_DOUT",
            "10": "ARM", "11": "DAC_CS", "12": "DAC_SDI", "14": "DAC_SCK",
            "27": "+5V", "28": "GND", "29": "GND", "30": "GND"}),
        ("J5", "Conn_3", "HOST_LINK_TP", {"1": "HOST_RXD", "2": "HOST_TXD", "3": "GND"}),
        ("R34", "R", "10k", {"1": "ADC_DOUT", "2": "+5V"}),
        ("R38", "R", "100k", {"1": "ADC_CS", "2": "+5V"}),
        ("R39", "R", "100k", {"1": "ADC_CLK", "2": "GND"}),
        ("R35", "R", "100k", {"1": "DAC_CS", "2": "+5V"}),
        ("R36", "R", "100k", {"1": "DAC_SDI", "2": "GND"}),
        ("R37", "R", "100k", {"1": "DAC_SCK", "2": "GND"}),
        ("C33", "C", "10u", {"1": "+5V", "2": "GND"}),
    ]),
    ("ARM: jumper, two charge pumps (rising / falling edges), Q1+Q2 in series, relay coil, opto to E/S", [
        ("JP1", "Jumper", "ARM_JUMPER", {"1": "ARM", "2": "ARM_J"}),
        ("R11", "R", "100k", {"1": "ARM_J", "2": "+5V"}),
        ("U4", "74LVC1G04", "74LVC1G04", {"2": "ARM_J", "3": "GND", "4": "ARM_N", "5": "+5V"}),
        ("C4", "C", "100n", {"1": "+5V", "2": "GND"}),
        ("R12", "R", "220", {"1": "ARM_J", "2": "CPP1"}),
        ("C12", "C", "1u", {"1": "CPP1", "2": "CP_A1"}),
        ("R13", "R", "4.7k", {"1": "CP_A1", "2": "GND"}),
        ("D9", "BAT54S", "BAT54S", {"1": "GND", "3": "CP_A1", "2": "CP_GP"}),
        ("C16", "C", "100n", {"1": "CP_GP", "2": "GND"}),
        ("R16", "R", "43k", {"1": "CP_GP", "2": "GND"}),
        ("R14", "R", "220", {"1": "ARM_N", "2": "CPN1"}),
        ("C14", "C", "1u", {"1": "CPN1", "2": "CP_A2"}),
        ("R15", "R", "4.7k", {"1": "CP_A2", "2": "GND"}),
        ("D10", "BAT54S", "BAT54S", {"1": "GND", "3": "CP_A2", "2": "CP_GN"}),
        ("C17", "C", "100n", {"1": "CP_GN", "2": "GND"}),
        ("R17", "R", "43k", {"1": "CP_GN", "2": "GND"}),
        ("R32", "R", "100", {"1": "CP_GP", "2": "Q1G"}),
        ("R33", "R", "100", {"1": "CP_GN", "2": "Q2G"}),
        ("Q1", "BSS138", "BSS138", {"1": "Q1G", "2": "GND", "3": "Q_MID"}),
        ("Q2", "BSS138", "BSS138", {"1": "Q2G", "2": "Q_MID", "3": "RELAY_DRV"}),
        ("D7", "D", "1N4148W", {"1": "FLY", "2": "RELAY_DRV"}),
        ("D8", "D_Zener", "BZX84C12", {"1": "FLY", "2": "+5V"}),
        ("R18", "R", "390", {"1": "+5V", "2": "LED_R"}),
        ("D11", "D", "1N4148W", {"1": "LED_A", "2": "LED_R"}),
        ("U5", "PC817", "PC817", {"1": "LED_A", "2": "RELAY_DRV", "4": "ES_C", "3": "ES"}),
        ("R19", "R", "1k", {"1": "GND", "2": "ES_C"}),
        ("R20", "R", "2.2k", {"1": "ES", "2": "-6V"}),
    ]),
    ("DAC, references, level shifter, mid point", [
        ("U7", "REF30xx", "REF3030", {"1": "+5V", "2": "+3V0", "3": "GND"}),
        ("C27", "C", "1u", {"1": "+5V", "2": "GND"}),
        ("C7", "C", "1u", {"1": "+3V0", "2": "GND"}),
        ("U1", "74LVC125A", "74LVC125A", {"1": "GND", "2": "DAC_CS", "3": "DAC_CS_3V", "4": "GND", "5": "DAC_SDI",
                                           "6": "DAC_SDI_3V", "7": "GND", "8": "DAC_SCK_3V", "9": "DAC_SCK",
                                           "10": "GND", "12": "GND", "13": "+3V0", "14": "+3V0"}),
        ("C1", "C", "100n", {"1": "+3V0", "2": "GND"}),
        ("U2", "MCP4921", "MCP4921-E/P", {"1": "+3V0", "2": "DAC_CS_3V", "3": "DAC_SCK_3V", "4": "DAC_SDI_3V",
                                          "5": "GND", "6": "+3V0", "7": "GND", "8": "VDAC_RAW"}),
        ("C2", "C", "100n", {"1": "+3V0", "2": "GND"}),
        ("R5", "R", "100k", {"1": "+3V0", "2": "VDAC_RAW"}),
        ("R6", "R", "100k", {"1": "VDAC_RAW", "2": "GND"}),
        ("U3", "OPA2333", "OPA2333", {"3": "VDAC_RAW", "2": "VDAC", "1": "VDAC", "5": "VMID_DIV", "6": "VMID",
                                      "7": "VMID", "8": "+3V0", "4": "GND"}),
        ("C3", "C", "100n", {"1": "+3V0", "2": "GND"}),
        ("R7", "R", "10.0k", {"1": "+3V0", "2": "VMID_DIV"}),
        ("R8", "R", "10.0k", {"1": "VMID_DIV", "2": "GND"}),
    ]),
    ("Output stage: OPA548 difference amplifier, V_out = 1.96 (V_dac - V_mid), fuse, relay, strip", [
        ("R1", "R", "10.0k", {"1": "VMID", "2": "OPA_INN"}),
        ("R2", "R", "19.6k", {"1": "OPA_INN", "2": "VOUT_STAGE"}),
        ("R3", "R", "10.0k", {"1": "VDAC", "2": "OPA_INP"}),
        ("R4", "R", "19.6k", {"1": "OPA_INP", "2": "GND"}),
        ("U9", "OPA548", "OPA548", {"2": "OPA_INP", "1": "OPA_INN", "7": "ES", "5": "ILIM", "4": "+6V",
                                    "6": "VOUT_STAGE", "3": "-6V"}),
        ("HS1", "Mechanical", "HEATSINK_TO220", {}),
        ("R9", "R", "30.9k", {"1": "ILIM", "2": "-6V"}),
        ("R10", "R", "3.3", {"1": "VOUT_STAGE", "2": "SNUB"}),
        ("C10", "C", "100n", {"1": "SNUB", "2": "GND"}),
        ("D5", "D", "SS14", {"1": "+6V", "2": "VOUT_STAGE"}),
        ("D6", "D", "SS14", {"1": "VOUT_STAGE", "2": "-6V"}),
        ("C9", "C", "10u", {"1": "+6V", "2": "GND"}),
        ("C11", "C", "10u", {"1": "GND", "2": "-6V"}),
        ("C32", "C", "10n", {"1": "+6V", "2": "-6V"}),
        ("F1", "Fuse", "1.6A_T", {"1": "VOUT_STAGE", "2": "VOUT_FUSED"}),
        ("C34", "C", "100u", {"1": "VOUT_FUSED", "2": "GND"}),
        ("FH1", "Mechanical", "FUSEHOLDER_5x20", {}),
        ("K1", "Relay_DPDT", "TQ2-5V", {"1": "+5V", "10": "RELAY_DRV", "3": "STRIP_P", "4": "VOUT_FUSED",
                                        "2": "STRIP_N", "8": "STRIP_P", "7": "VOUT_FUSED", "9": "STRIP_N"}),
        ("D12", "D_TVS", "SMAJ5.0CA", {"1": "STRIP_P", "2": "STRIP_N"}),
        ("R21", "R", "0.1", {"1": "STRIP_N", "2": "GND"}),
        ("J2", "Conn_2", "STRIP", {"1": "STRIP_P", "2": "STRIP_N"}),
    ]),
    ("Sense: 4.096 V, current (CH0), read-back (CH1), laser (CH2), dac_monitor (CH3), MCP3208", [
        ("U8", "REF30xx", "REF3040", {"1": "+5V", "2": "+4V096", "3": "GND"}),
        ("C30", "C", "1u", {"1": "+5V", "2": "GND"}),
        ("C8", "C", "1u", {"1": "+4V096", "2": "GND"}),
        ("U10", "OPA2333", "OPA2333", {"3": "+4V096", "2": "VREF4_BUF", "1": "VREF4_BUF", "5": "V2048_DIV",
                                       "6": "V2048", "7": "V2048", "8": "+5V", "4": "GND"}),
        ("C13", "C", "100n", {"1": "+5V", "2": "GND"}),
        ("R24", "R", "10.0k", {"1": "+4V096", "2": "V2048_DIV"}),
        ("R25", "R", "10.0k", {"1": "V2048_DIV", "2": "GND"}),
        ("U6", "INA826", "INA826", {"4": "STRIP_N", "1": "GND", "2": "RG1", "3": "RG2", "6": "V2048",
                                    "8": "+6V", "7": "INA_OUT", "5": "-6V"}),
        ("R22", "R", "5.49k", {"1": "RG1", "2": "RG2"}),
        ("C5", "C", "100n", {"1": "+6V", "2": "GND"}),
        ("C6", "C", "100n", {"1": "GND", "2": "-6V"}),
        ("R23", "R", "1k", {"1": "INA_OUT", "2": "ADC_CH0"}),
        ("C23", "C", "100n", {"1": "ADC_CH0", "2": "GND"}),
        ("D13", "BAT54S", "BAT54S", {"1": "GND", "3": "ADC_CH0", "2": "+5V"}),
        ("R26", "R", "20.0k", {"1": "STRIP_P", "2": "RB_DIV"}),
        ("R27", "R", "20.0k", {"1": "VREF4_BUF", "2": "RB_DIV"}),
        ("U11", "OPA2333", "OPA2333", {"3": "RB_DIV", "2": "RB_BUF", "1": "RB_BUF", "5": "GND", "6": "U11B_OUT",
                                       "7": "U11B_OUT", "8": "+5V", "4": "GND"}),
        ("C15", "C", "100n", {"1": "+5V", "2": "GND"}),
        ("R28", "R", "1k", {"1": "RB_BUF", "2": "ADC_CH1"}),
        ("C28", "C", "100n", {"1": "ADC_CH1", "2": "GND"}),
        ("D14", "BAT54S", "BAT54S", {"1": "GND", "3": "ADC_CH1", "2": "+5V"}),
        ("J4", "Conn_2", "LASER", {"1": "LASER_IN", "2": "GND"}),
        ("R30", "R", "2.21k", {"1": "LASER_IN", "2": "ADC_CH2"}),
        ("R31", "R", "10.0k", {"1": "ADC_CH2", "2": "GND"}),
        ("C31", "C", "100n", {"1": "ADC_CH2", "2": "GND"}),
        ("D15", "BAT54S", "BAT54S", {"1": "GND", "3": "ADC_CH2", "2": "+5V"}),
        ("R29", "R", "1k", {"1": "VDAC", "2": "ADC_CH3"}),
        ("C29", "C", "100n", {"1": "ADC_CH3", "2": "GND"}),
        ("D16", "BAT54S", "BAT54S", {"1": "GND", "3": "ADC_CH3", "2": "+5V"}),
        ("U12", "MCP3208", "MCP3208-CI/P", {"1": "ADC_CH0", "2": "ADC_CH1", "3": "ADC_CH2", "4": "ADC_CH3",
                                            "5": "GND", "6": "GND", "7": "GND", "8": "GND", "16": "+5V",
                                            "15": "+4V096", "10": "ADC_CS", "13": "ADC_CLK", "11": "ADC_DIN",
                                            "12": "ADC_DOUT", "14": "GND", "9": "GND"}),
        ("C18", "C", "100n", {"1": "+5V", "2": "GND"}),
        ("C19", "C", "100n", {"1": "+4V096", "2": "GND"}),
    ]),
    ("Power: bench input +-9..12 V, fuses, reverse-polarity shunts, LM317 / LM337 to +-6 V", [
        ("J3", "Conn_3", "BENCH_PM9V", {"1": "VIN_P", "2": "GND", "3": "VIN_N"}),
        ("F2", "Fuse", "2A_T", {"1": "VIN_P", "2": "VIN_PF"}),
        ("FH2", "Mechanical", "FUSEHOLDER_5x20", {}),
        ("F3", "Fuse", "2A_T", {"1": "VIN_N", "2": "VIN_NF"}),
        ("FH3", "Mechanical", "FUSEHOLDER_5x20", {}),
        ("D1", "D", "SS34", {"1": "VIN_PF", "2": "GND"}),
        ("D2", "D", "SS34", {"1": "GND", "2": "VIN_NF"}),
        ("C20", "CP", "470u", {"1": "VIN_PF", "2": "GND"}),
        ("C21", "CP", "470u", {"1": "GND", "2": "VIN_NF"}),
        ("U13", "LM317", "LM317", {"3": "VIN_PF", "2": "+6V", "1": "ADJ_P"}),
        ("R40", "R", "240", {"1": "+6V", "2": "ADJ_P"}),
        ("R41", "R", "910", {"1": "ADJ_P", "2": "GND"}),
        ("D3", "D", "1N4002", {"1": "VIN_PF", "2": "+6V"}),
        ("C25", "C", "10u", {"1": "+6V", "2": "GND"}),
        ("U14", "LM337", "LM337", {"2": "VIN_NF", "3": "-6V", "1": "ADJ_N"}),
        ("R42", "R", "240", {"1": "-6V", "2": "ADJ_N"}),
        ("R43", "R", "910", {"1": "ADJ_N", "2": "GND"}),
        ("D4", "D", "1N4002", {"1": "-6V", "2": "VIN_NF"}),
        ("C26", "C", "10u", {"1": "GND", "2": "-6V"}),
    ]),
]

# ---------------------------------------------------------------- geometry (mm, on the 1.27 mm grid)

G = 1.27


def mm(units):
    """Grid units (1.27 mm) to a number string."""
    v = round(units * G, 4)
    s = f"{v:.4f}".rstrip("0").rstrip(".")
    return s if s not in ("-0", "") else "0"


def uid(*parts):
    return str(uuid.uuid5(NS, "/".join(parts)))


def q(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


FONT = "(effects (font (size 1.27 1.27)))"
FONT_HIDE = "(effects (font (size 1.27 1.27)) hide)"
STROKE = "(stroke (width 0.254) (type default) (color 0 0 0 0))"


class Sym:
    """A library symbol: its pins' positions (grid units, library Y up) and its drawing."""

    def __init__(self, name):
        self.name = name
        self.pins = {}        # number -> (name, x, y, angle) ; x, y = the connection point
        self.draw = []
        if name in TWO_PIN:
            prefix, body, n1, n2 = TWO_PIN[name]
            self.prefix = prefix
            self.pins["1"] = (n1, -3, 0, 0)
            self.pins["2"] = (n2, 3, 0, 180)
            self.width, self.height = 6, 2
            self.hide_names = True
            self.draw = self._two_pin_body(body)
        else:
            prefix, left, right = BOXES[name]
            self.prefix = prefix
            n = max(len(left), len(right), 1)
            longest = max([len(p[1]) for p in left + right] + [2])
            half = max(4, (longest * 2 + 5) // 2)          # box half-width, grid units
            self.hide_names = False
            top = n                                     # pins at y = top-1, top-3, ...
            for i, (num, pname) in enumerate(left):
                self.pins[num] = (pname, -half - 2, top - 1 - 2 * i, 0)
            for i, (num, pname) in enumerate(right):
                self.pins[num] = (pname, half + 2, top - 1 - 2 * i, 180)
            self.width, self.height = 2 * half + 4, 2 * n + 2
            self.draw = [f"(rectangle (start {mm(-half)} {mm(top + 1)}) (end {mm(half)} {mm(top - 2 * n - 1)}) "
                         f"{STROKE} (fill (type background)))"]
            self.box_top = top + 1

    def _two_pin_body(self, body):
        pl = lambda pts: "(polyline (pts " + " ".join(f"(xy {x} {y})" for x, y in pts) + f") {STROKE} (fill (type none)))"
        if body == "R":
            return ["(rectangle (start -2.54 1.016) (end 2.54 -1.016) " + STROKE + " (fill (type none)))"]
        if body in ("C", "CP"):
            out = [pl([(-0.508, 1.778), (-0.508, -1.778)]), pl([(0.508, 1.778), (0.508, -1.778)]),
                   pl([(-2.54, 0), (-0.508, 0)]), pl([(0.508, 0), (2.54, 0)])]
            if body == "CP":
                out.append(pl([(-1.778, 1.524), (-1.778, 0.508)]))
                out.append(pl([(-2.286, 1.016), (-1.27, 1.016)]))
            return out
        if body in ("D", "Z"):
            # pin 1 = K on the left: the bar on the left, the triangle pointing left
            out = [pl([(1.27, 1.27), (-1.27, 0), (1.27, -1.27), (1.27, 1.27)]),
                   pl([(-2.54, 0), (2.54, 0)])]
            out.append(pl([(-1.27, 1.27), (-1.27, -1.27)]) if body == "D"
                       else pl([(-0.762, 1.27), (-1.27, 1.27), (-1.27, -1.27), (-1.778, -1.27)]))
            return out
        if body == "TVS":
            return [pl([(-2.54, 1.27), (0, 0), (-2.54, -1.27), (-2.54, 1.27)]),
                    pl([(2.54, 1.27), (0, 0), (2.54, -1.27), (2.54, 1.27)]),
                    pl([(-0.508, 1.27), (0, 1.27), (0, -1.27), (0.508, -1.27)])]
        if body == "F":
            return ["(rectangle (start -2.54 0.762) (end 2.54 -0.762) " + STROKE + " (fill (type none)))",
                    pl([(-2.54, 0), (2.54, 0)])]
        if body == "JP":
            return [pl([(-2.54, 0), (-1.27, 0)]), pl([(1.27, 0), (2.54, 0)]),
                    "(arc (start -1.27 0) (mid 0 1.27) (end 1.27 0) " + STROKE + " (fill (type none)))"]
        raise ValueError(body)

    def lib(self, prefix=True):
        out = [f"(symbol {q((LIB + ':' if prefix else '') + self.name)}" + (" (pin_numbers hide)" if self.name in TWO_PIN else "")
               + " (pin_names (offset 1.016)" + (" hide" if self.hide_names else "") + ")"
               + " (in_bom yes) (on_board yes)"]
        ytop = 2 if self.name in TWO_PIN else getattr(self, "box_top", 2) + 1
        out.append(f'  (property "Reference" {q(self.prefix)} (id 0) (at 0 {mm(ytop + 1)} 0) {FONT})')
        out.append(f'  (property "Value" {q(self.name)} (id 1) (at 0 {mm(ytop)} 0) {FONT})')
        out.append(f'  (property "Footprint" "" (id 2) (at 0 0 0) {FONT_HIDE})')
        out.append(f'  (property "Datasheet" "" (id 3) (at 0 0 0) {FONT_HIDE})')
        out.append(f"  (symbol {q(self.name + '_0_1')}")
        out += ["    " + d for d in self.draw]
        out.append("  )")
        out.append(f"  (symbol {q(self.name + '_1_1')}")
        for num, (pname, x, y, ang) in sorted(self.pins.items(), key=lambda kv: int(kv[0])):
            out.append(f"    (pin passive line (at {mm(x)} {mm(y)} {ang}) (length 2.54) "
                       f"(name {q(pname)} {FONT}) (number {q(num)} {FONT}))")
        out.append("  )")
        out.append(")")
        return out


# ---------------------------------------------------------------- layout and writing

SHEET_W, SHEET_H = 841, 594           # A1, mm
MARGIN = 20


def build():
    syms = {}
    for _, parts in BLOCKS:
        for _, sname, _, _ in parts:
            syms.setdefault(sname, Sym(sname))

    items, texts = [], []   # placed symbols; block titles
    col_w = (SHEET_W - 2 * MARGIN) / 3
    col_x = [MARGIN + i * col_w for i in range(3)]
    col_y = [MARGIN + 10] * 3
    for title, parts in BLOCKS:
        # the block goes into the column whose bottom is highest
        c = min(range(3), key=lambda i: col_y[i])
        x0, y = col_x[c], col_y[c]
        texts.append((title, x0, y))
        y += 8
        x, row_h = x0, 0
        for ref, sname, value, pins in parts:
            s = syms[sname]
            w = s.width * G + 44         # room for the labels on both sides
            h = s.height * G + 10
            if x + w > x0 + col_w - 4 and x > x0:
                x, y = x0, y + row_h
                row_h = 0
            # symbol origin: snap to the grid; labels extend ~20 mm on either side
            ox = round((x + 22 + s.width * G / 2) / G)
            oy = round((y + 6 + (s.height / 2) * G) / G)
            items.append((ref, sname, value, pins, ox, oy))
            x += w
            row_h = max(row_h, h)
        col_y[c] = y + row_h + 12

    lines = ["(kicad_sch (version 20211123) (generator eeschema)", "",
             f"  (uuid {uid('sheet')})", "", '  (paper "A1")', "",
             "  (title_block", '    (title "IPMC reference drive v2")', '    (date "2026-12-22")', '    (rev "2")',
             '    (company "ipmc")', '    (comment 1 "Generated by hardware/kicad/gen_schematic.py: do not edit by hand")',
             '    (comment 2 "Nets by labels at the pin ends; BOM: hardware/bom.csv; pin map: hardware/README.md")',
             "  )", "", "  (lib_symbols"]
    for name in sorted(syms):
        lines += ["    " + l for l in syms[name].lib()]
    lines.append("  )")
    lines.append("")

    for title, x, y in texts:
        gx, gy = round(x / G), round(y / G)
        lines.append(f"  (text {q(title)} (at {mm(gx)} {mm(gy)} 0)")
        lines.append("    (effects (font (size 2.54 2.54) bold) (justify left bottom))")
        lines.append(f"    (uuid {uid('text', title)})")
        lines.append("  )")

    for ref, sname, value, pins, ox, oy in items:
        s = syms[sname]
        for num, (pname, px, py, ang) in sorted(s.pins.items(), key=lambda kv: int(kv[0])):
            ax, ay = ox + px, oy - py      # library Y up, schematic Y down
            net = pins.get(num)
            if net is None:
                lines.append(f"  (no_connect (at {mm(ax)} {mm(ay)}) (uuid {uid('nc', ref, num)}))")
                continue
            # a pin pointing right (angle 0) is on the left side: the label reads leftwards
            lang, just = (180, "right bottom") if ang == 0 else (0, "left bottom")
            lines.append(f"  (label {q(net)} (at {mm(ax)} {mm(ay)} {lang})")
            lines.append(f"    (effects (font (size 1.27 1.27)) (justify {just}))")
            lines.append(f"    (uuid {uid('label', ref, num)})")
            lines.append("  )")

    for ref, sname, value, pins, ox, oy in items:
        s = syms[sname]
        su = uid("sym", ref)
        ytop = (2 if sname in TWO_PIN else s.box_top + 1)
        lines.append(f"  (symbol (lib_id {q(LIB + ':' + sname)}) (at {mm(ox)} {mm(oy)} 0) (unit 1)")
        lines.append("    (in_bom yes) (on_board yes)")
        lines.append(f"    (uuid {su})")
        lines.append(f'    (property "Reference" {q(ref)} (id 0) (at {mm(ox)} {mm(oy - ytop - 1)} 0) {FONT})')
        lines.append(f'    (property "Value" {q(value)} (id 1) (at {mm(ox)} {mm(oy - ytop)} 0) {FONT})')
        lines.append(f'    (property "Footprint" "" (id 2) (at {mm(ox)} {mm(oy)} 0) {FONT_HIDE})')
        lines.append(f'    (property "Datasheet" "" (id 3) (at {mm(ox)} {mm(oy)} 0) {FONT_HIDE})')
        for num in sorted(s.pins, key=int):
            lines.append(f"    (pin {q(num)} (uuid {uid('pin', ref, num)}))")
        lines.append("  )")

    lines += ["", "  (sheet_instances", '    (path "/" (page "1"))', "  )", "", "  (symbol_instances"]
    for ref, sname, value, pins, ox, oy in sorted(items, key=lambda it: it[0]):
        lines.append(f'    (path "/{uid("sym", ref)}"')
        lines.append(f'      (reference {q(ref)}) (unit 1) (value {q(value)}) (footprint "")')
        lines.append("    )")
    lines += ["  )", ")", ""]
    lib = ["(kicad_symbol_lib (version 20211014) (generator gen_schematic.py)"]
    for name in sorted(syms):
        lib += ["  " + l for l in syms[name].lib(prefix=False)]
    lib += [")", ""]
    return "\n".join(lines), "\n".join(lib)


def project():
    return {
        "board": {"design_settings": {}, "layer_presets": []},
        "boards": [],
        "cvpcb": {"equivalence_files": []},
        "libraries": {"pinned_footprint_libs": [], "pinned_symbol_libs": []},
        "meta": {"filename": "ipmc-drive.kicad_pro", "version": 1},
        "net_settings": {"classes": [{"name": "Default", "clearance": 0.2, "track_width": 0.25,
                                      "via_diameter": 0.8, "via_drill": 0.4, "wire_width": 6,
                                      "bus_width": 12, "diff_pair_gap": 0.25, "diff_pair_via_gap": 0.25,
                                      "diff_pair_width": 0.2, "line_style": 0, "microvia_diameter": 0.3,
                                      "microvia_drill": 0.1, "pcb_color": "rgba(0, 0, 0, 0.000)",
                                      "schematic_color": "rgba(0, 0, 0, 0.000)"}],
                         "meta": {"version": 2}, "net_colors": None},
        "pcbnew": {"last_paths": {}, "page_layout_descr_file": ""},
        "schematic": {"legacy_lib_dir": "", "legacy_lib_list": []},
        "sheets": [[uid("sheet"), ""]],
        "text_variables": {},
    }


SYM_LIB_TABLE = """(sym_lib_table
  (lib (name "ipmc-drive")(type "KiCad")(uri "${KIPRJMOD}/ipmc-drive.kicad_sym")(options "")(descr "the drive v2's symbols, written by gen_schematic.py"))
)
"""


def main():
    sch, lib = build()
    with open(os.path.join(HERE, "ipmc-drive.kicad_sch"), "w") as f:
        f.write(sch)
    # the same symbols as a library, so that KiCad finds the schematic's lib_ids (ERC, updates)
    with open(os.path.join(HERE, "ipmc-drive.kicad_sym"), "w") as f:
        f.write(lib)
    with open(os.path.join(HERE, "sym-lib-table"), "w") as f:
        f.write(SYM_LIB_TABLE)
    with open(os.path.join(HERE, "ipmc-drive.kicad_pro"), "w") as f:
        json.dump(project(), f, indent=2)
        f.write("\n")
    n = sum(len(p) for _, p in BLOCKS)
    print(f"wrote ipmc-drive.kicad_sch ({n} symbols), ipmc-drive.kicad_pro, ipmc-drive.kicad_sym, sym-lib-table")


if __name__ == "__main__":
    main()
