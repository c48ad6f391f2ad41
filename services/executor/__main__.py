import sys

from protocol.bus import process_main
from services.executor.service import start

sys.exit(process_main("executor", start))
