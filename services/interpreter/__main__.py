import sys

from protocol.bus import process_main
from services.interpreter.service import add_arguments, start

sys.exit(process_main("interpreter", start, add_arguments=add_arguments))
