"""A small store for the annotator tests: three hammers and a mug at resolution 24.

Segmentations are the generator's ground truth (segment k = part k, stored as
mode ``ground_truth``), so every face's part is known; the first hammer gets
a few Panda grasps on its handle and two templates for the grasp view.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import viser

from annotator.app import AnnotatorApp
from db import Store
from planner.dataset import generate_object
from planner.sdf import compute_sdf
from server import pipeline
from tests.annotator.fakes import FakeClient


def _gt_parts(obj):
    return [dict(name=n, segment_ids=[i]) for i, n in enumerate(obj.part_names)
            if np.any(obj.face_part == i)]


def build_store(path, *, label_first: int = 3, grasps: int = 3) -> Store:
    objs = [generate_object("hammer", i, 0, resolution=24) for i in range(4)]
    objs.append(generate_object("mug", 0, 0, resolution=24))
    store = Store(path)
    pipeline.store_generated(store, objs)
    pipeline.ensure_hands(store)
    rows = store.list_objects()
    for k, (row, obj) in enumerate(zip(rows, objs, strict=True)):
        seg = np.where(obj.face_part < 0, 0, obj.face_part)
        labelled = k < label_first or obj.category == "mug"
        sdf = compute_sdf(obj.vertices, obj.faces, rays=9)
        sdf = np.where(np.isfinite(sdf), sdf, np.nanmedian(sdf))
        store.add_segmentation(row.id, segment=seg, sdf=sdf, params={}, mode="ground_truth",
                               parts=_gt_parts(obj) if labelled else None)
    if grasps:
        first = rows[0].id
        rep = pipeline.plan_part(store, first, "handle", "panda", n_grasps=grasps, seed=0)
        store.add_templates([
            dict(category="hammer", part_name="handle", hand="panda",
                 T_part_tcp=np.array(g["T_part_tcp"]), transferability=0.9 - 0.2 * i,
                 q0=0.1, q1=0.02, q2=0.8, sc=0.75, optimised=i == 0,
                 source_grasp_id=g["id"])
            for i, g in enumerate(rep["grasps"][:2])])
    return store


@pytest.fixture(scope="session")
def _template_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("annotator-store") / "partgrasp.sqlite"
    build_store(path).close()  # closing checkpoints the WAL into the one file
    return path


@pytest.fixture
def store_path(_template_store, tmp_path):
    """A fresh copy of the small store for each test (built once per session)."""
    path = tmp_path / "partgrasp.sqlite"
    shutil.copyfile(_template_store, path)
    return path


@pytest.fixture
def objects():
    """The generated objects of :func:`build_store` (same order as the store ids)."""
    return ([generate_object("hammer", i, 0, resolution=24) for i in range(4)]
            + [generate_object("mug", 0, 0, resolution=24)])


@pytest.fixture
def env(store_path):
    """``(app, client)``: the app over a fresh store and a fake client (no browser)."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    store = Store(store_path)
    yield AnnotatorApp(store, server, store_path), FakeClient(server)
    server.stop()
    store.close()
