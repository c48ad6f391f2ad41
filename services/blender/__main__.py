import sys

from protocol.bus import process_main
from services.blender.service import start

sys.exit(process_main("blender", start))
