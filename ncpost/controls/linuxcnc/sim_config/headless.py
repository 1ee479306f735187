#!/usr/bin/python3
"""ncpost's headless LinuxCNC display: machine on, all joints homed, then idle until SIGTERM.

LinuxCNC runs the [DISPLAY] program as its foreground process and shuts down when it exits,
so ending this process (SIGTERM) stops the whole control cleanly.
"""
import os
import signal
import sys
import time

import linuxcnc

signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
with open("headless.pid", "w") as pid_file:
    pid_file.write(f"{os.getpid()}\n")
status = linuxcnc.stat()
command = linuxcnc.command()
command.state(linuxcnc.STATE_ESTOP_RESET)
command.state(linuxcnc.STATE_ON)
command.wait_complete()
command.home(-1)
command.wait_complete()
while True:
    time.sleep(1)
