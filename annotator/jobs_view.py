"""Jobs view: start a template build or an evaluation, follow progress, cancel.

Jobs run in their own processes (``server.jobs.start_job``); this view only
reads their rows from the store. While the view is shown, a thread refreshes
the list every :data:`REFRESH_S` seconds: one progress bar and a cancel
button per unfinished job, the last few finished ones below. Starting and
cancelling need a tutor key, re-checked when the button is pressed (the view
is only offered to tutor and admin keys).

A job started here gets the REST API's limits: its parameters are checked by
its kind (``check_params``: at most ``server.limits.MAX_PER_PART``
templates per part) and at most ``Settings.max_running_jobs`` jobs are queued
or running at once (``PARTGRASP_MAX_RUNNING_JOBS``; beyond, the tutor is told
so and nothing is recorded).
"""

from __future__ import annotations

import logging
import threading

from annotator.access import requires
from annotator.markup import escape
from server import jobs
from server.limits import MAX_PER_PART

log = logging.getLogger(__name__)

REFRESH_S = 1.0
"""Seconds between refreshes of the job list while the view is shown."""
SHOW_FINISHED = 5
"""Finished jobs listed under the running ones."""


class JobsView:
    """Start, follow and cancel background jobs, for one client."""

    def __init__(self, app, client, access) -> None:
        from server import pipeline

        self.app, self.client, self.store, self.access = app, client, app.store, access
        self.visible = False
        self.job_widgets: dict[int, tuple] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        gui = client.gui
        cats = [c.name for c in self.store.list_categories()] or ["hammer"]
        hands = sorted((h.name for h in pipeline.list_hands(self.store)),
                       key=lambda n: (n != "panda", n))
        self.folder = gui.add_folder("Jobs", order=60)
        with self.folder:
            self.category_dd = gui.add_dropdown("Category", cats, initial_value=cats[0])
            self.hand_dd = gui.add_dropdown("Hand", hands, initial_value=hands[0])
            self.per_part = gui.add_number("Templates per part", initial_value=10, min=1,
                                           max=MAX_PER_PART, step=1)
            self.labels_dd = gui.add_dropdown("Labels", ("ground-truth", "stored"),
                                              initial_value="stored")
            self.build_btn = gui.add_button("Start template build")
            self.eval_btn = gui.add_button("Start evaluation")
            self.running_folder = gui.add_folder("Running")
            self.finished_md = gui.add_markdown("")
        self.build_btn.on_click(lambda _: self.start("templates_build"))
        self.eval_btn.on_click(lambda _: self.start("evaluate"))

    def params(self, kind: str) -> dict:
        p = {"category": self.category_dd.value, "hand": self.hand_dd.value,
             "labels": self.labels_dd.value}
        if kind == "templates_build":
            p["per_part"] = int(self.per_part.value)
        return p

    def refuse(self, message: str) -> None:
        """The answer of a handler the client's key may not run (see ``requires``)."""
        self.client.add_notification("Not allowed", message, color="red",
                                     auto_close_seconds=8.0)

    @requires("tutor")
    def start(self, kind: str) -> int | None:
        """Start a job of ``kind`` with the chosen parameters; return its id (None: refused,
        with a notification saying why, and nothing recorded)."""
        try:
            job_id = jobs.start_job(self.app.store_path, kind, self.params(kind),
                                    max_running=self.app.settings.max_running_jobs)
        except jobs.TooManyJobs as err:
            self.client.add_notification("Not started: too many jobs", str(err), color="red",
                                         auto_close_seconds=8.0)
            return None
        except (ValueError, KeyError, OverflowError) as err:
            self.client.add_notification("Cannot start", str(err), color="red",
                                         auto_close_seconds=8.0)
            return None
        self.client.add_notification("Job started", f"{kind} job {job_id}",
                                     auto_close_seconds=4.0)
        self.refresh()
        return job_id

    @requires("tutor")
    def cancel(self, job_id: int) -> dict | None:
        """Ask job ``job_id`` to stop; return its status."""
        status = jobs.cancel_job(self.app.store_path, job_id)
        self.refresh()
        return status

    def refresh(self) -> None:
        """Re-read the jobs: progress bars for unfinished ones, a list of finished ones."""
        with self._lock:
            rows = self.store.list_jobs()
            live = [j for j in rows if not j.finished]
            gui = self.client.gui
            for jid in list(self.job_widgets):
                if jid not in {j.id for j in live}:
                    for h in self.job_widgets.pop(jid):
                        h.remove()
            for j in live:
                frac = 0.0 if not j.progress_total else 100.0 * j.progress_done / j.progress_total
                text = (f"**job {j.id}** {escape(j.kind)} "
                        f"({escape(j.params.get('category', ''))}): {escape(j.status)}"
                        f", {j.progress_done}/{j.progress_total or '?'}"
                        + (" - cancelling" if j.cancel_requested else ""))
                if j.id not in self.job_widgets:
                    with self.running_folder:
                        md = gui.add_markdown(text)
                        bar = gui.add_progress_bar(frac, animated=j.status == "running")
                        btn = gui.add_button(f"Cancel job {j.id}", color="red")
                    btn.on_click(lambda _e, jid=j.id: self.cancel(jid))
                    self.job_widgets[j.id] = (md, bar, btn)
                else:
                    md, bar, btn = self.job_widgets[j.id]
                    md.content, bar.value = text, frac
                    btn.disabled = j.cancel_requested
            done = [j for j in rows if j.finished][-SHOW_FINISHED:][::-1]
            self.finished_md.content = "\n".join(
                [f"- job {j.id} {escape(j.kind)}: **{escape(j.status)}**"
                 + (f" ({escape(j.error, 200)})" if j.error else "") for j in done]
            ) or "No finished jobs."

    def _loop(self) -> None:
        while not self._stop.wait(REFRESH_S):
            try:
                self.refresh()
            except Exception:  # the client may have gone; stop quietly
                log.debug("jobs refresh stopped", exc_info=True)
                return

    def set_visible(self, visible: bool) -> None:
        self.visible = visible
        self.folder.visible = visible
        if visible:
            self.refresh()
            if self._thread is None or not self._thread.is_alive():
                self._stop.clear()
                self._thread = threading.Thread(target=self._loop, daemon=True,
                                                name="annotator-jobs")
                self._thread.start()
        else:
            self._stop.set()

    def close(self) -> None:
        self._stop.set()
