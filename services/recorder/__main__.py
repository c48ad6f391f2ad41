import sys

from protocol.bus import process_main
from services.recorder.service import add_arguments, start

sys.exit(process_main("recorder", start, add_arguments=add_arguments))
