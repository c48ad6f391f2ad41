import sys

from protocol.bus import process_main
from services.interpreter.service import start

sys.exit(process_main("interpreter", start))
