import sys

from protocol.bus import process_main
from services.planner.service import start

sys.exit(process_main("planner", start))
