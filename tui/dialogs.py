"""The UI's dialogs: opening a program (anywhere, programs only, or a typed path),
quitting while the machine runs (asked first; the machine brought to a controlled stop),
and a line typed for the machine (a touch-off, an MDI line)."""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import DirectoryTree, Input, Static

PROGRAM_SUFFIXES = (".ngc", ".nc", ".tap", ".mcap")  # G-code, and recordings to replay
BUSY_STATES = ("auto", "hold", "manual", "homing")  # moving: quitting asks first


class ProgramTree(DirectoryTree):
    """Folders and programs only: no hidden entries (``.git``, ``.venv``), no other files."""

    def filter_paths(self, paths: Iterable[Path]) -> Iterable[Path]:
        return [p for p in paths if not p.name.startswith(".") and
                (p.is_dir() or p.suffix.lower() in PROGRAM_SUFFIXES)]


class OpenProgram(ModalScreen[str | None]):
    """A program picker that can go anywhere: Enter on a file opens it, on a folder
    expands it; Backspace goes up a folder; or type a path (a folder moves there)."""

    BINDINGS = [Binding("escape", "dismiss(None)", "cancel"),
                Binding("backspace", "up", "parent folder")]
    DEFAULT_CSS = """
    #tree { height: 1fr; }
    #why { color: $error; height: auto; }
    """

    def __init__(self, root: str) -> None:
        super().__init__()
        self.root = Path(root).expanduser().resolve()

    def compose(self) -> ComposeResult:
        with Vertical(id="picker"):
            yield Static("Open a program (.ngc .nc .tap, or a .mcap recording): Enter opens, "
                         "Backspace goes up, Esc cancels; or type a path below")
            yield ProgramTree(self.root, id="tree")
            yield Input(str(self.root), placeholder="a file or a folder", id="where")
            yield Static("", id="why")

    def on_mount(self) -> None:
        self.query_one(ProgramTree).focus()

    def action_up(self) -> None:
        self.go_to(self.query_one(ProgramTree).path.resolve().parent)

    def go_to(self, folder: Path) -> None:
        self.query_one(ProgramTree).path = folder
        self.query_one("#where", Input).value = str(folder)
        self.query_one("#why", Static).update("")

    @on(DirectoryTree.FileSelected)
    def chosen(self, event: DirectoryTree.FileSelected) -> None:
        self.dismiss(str(event.path))

    @on(Input.Submitted, "#where")
    def typed(self, event: Input.Submitted) -> None:
        path = Path(event.value.strip()).expanduser()
        if not path.is_absolute():
            path = self.query_one(ProgramTree).path / path
        if path.is_dir():
            self.go_to(path.resolve())
        elif path.is_file():
            self.dismiss(str(path))
        else:
            self.query_one("#why", Static).update(f"no such file or folder: {path}")


class ConfirmQuit(ModalScreen[str | None]):
    """Quitting while a job or a jog is on: ``stop`` (the machine's controlled stop, on
    the path within the limits; the UI quits once it is at rest), ``leave`` it running
    (only for a UI that did not start the machine: its processes go on), or stay."""

    DEFAULT_CSS = """
    ConfirmQuit { align: center middle; }
    #ask { width: 64; height: auto; border: thick $error; background: $surface;
           padding: 1 2; }
    """

    BINDINGS = [Binding("s", "dismiss('stop')", "stop the machine, then quit"),
                Binding("l", "leave", "quit, leave it running"),
                Binding("escape", "dismiss(None)", "stay")]

    def __init__(self, what: str, may_leave: bool) -> None:
        super().__init__()
        self.what, self.may_leave = what, may_leave

    def action_leave(self) -> None:
        if self.may_leave:
            self.dismiss("leave")

    def compose(self) -> ComposeResult:
        leave = "\n  l  quit and leave it running" if self.may_leave else ""
        yield Static(f"The machine is {self.what}.\n\n"
                     f"  s  stop it (a controlled stop on the path), then quit{leave}\n"
                     "  Esc  stay", id="ask")


class AskLine(ModalScreen[str | None]):
    """One line typed for the machine: Enter gives it, Esc cancels; Up and Down go
    through the lines given before (``history``, oldest first)."""

    DEFAULT_CSS = """
    AskLine { align: center middle; }
    #box { width: 70; height: auto; border: thick $primary; background: $surface;
           padding: 0 1; }
    """
    BINDINGS = [Binding("escape", "dismiss(None)", "cancel"),
                Binding("up", "recall(-1)", "earlier", show=False),
                Binding("down", "recall(1)", "later", show=False)]

    def __init__(self, title: str, placeholder: str, history: list[str] | None = None
                 ) -> None:
        super().__init__()
        self.title_, self.placeholder = title, placeholder
        self.history = history if history is not None else []
        self.at = len(self.history)

    def compose(self) -> ComposeResult:
        with Vertical(id="box"):
            yield Static(self.title_)
            yield Input(placeholder=self.placeholder, id="line")

    def on_mount(self) -> None:
        self.query_one(Input).focus()

    def action_recall(self, step: int) -> None:
        if not self.history:
            return
        self.at = max(0, min(len(self.history), self.at + step))
        self.query_one(Input).value = self.history[self.at] if self.at < len(self.history) \
            else ""

    @on(Input.Submitted, "#line")
    def given(self, event: Input.Submitted) -> None:
        text = event.value.strip()
        self.dismiss(text or None)


def touch_off_words(text: str) -> tuple[str, float, str | None]:
    """``"x 12.5"`` or ``"X12.5 G55"``: the axis, its work coordinate here and the
    system (None: G54); ValueError naming what does not fit."""
    words = text.replace("=", " ").split()
    if words and len(words[0]) > 1 and words[0][0].lower() in "xyz":
        words = [words[0][0], words[0][1:]] + words[1:]
    if len(words) not in (2, 3) or words[0].lower() not in ("x", "y", "z"):
        raise ValueError("give an axis and its work coordinate here, e.g. 'x 0' or "
                         "'z 12.5 G55'")
    try:
        value = float(words[1])
    except ValueError:
        raise ValueError(f"{words[1]!r} is not a number of mm") from None
    return words[0].lower(), value, words[2].upper() if len(words) == 3 else None
