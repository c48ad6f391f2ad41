import sys

from services.hardware_sim.service import start
from protocol.bus import process_main

sys.exit(process_main("hardware_sim", start))
