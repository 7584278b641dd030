"""The demo's offline pipeline: it fills an empty store and resumes where it left off."""

from __future__ import annotations

from db import Store
from planner import dataset
from planner.transferability import MIN_FIT_GRASPS
from server import pipeline


def test_run_demo_builds_everything_once(tmp_path):
    objects = [dataset.generate_object("hammer", i, 0, resolution=24) for i in range(2)]
    objects.append(dataset.generate_object("mug", 0, 0, resolution=24))
    messages: list[str] = []
    with Store(tmp_path / "s.sqlite") as store:
        pipeline.store_generated(store, objects)
        # 2 hammers x 2 parts x 6 grasps: enough for the weights fit (MIN_FIT_GRASPS)
        summary = pipeline.run_demo(store, grasps_per_part=1, templates_per_part=4, workers=1,
                                    weight_grasps_per_instance=6, say=messages.append)
        assert summary["hammer"]["objects"] == 2 and summary["hammer"]["segmented"] == 2
        assert summary["hammer"]["parts"] >= 2 and summary["hammer"]["grasps"] >= 2
        assert summary["hammer"]["templates"] > 0
        # one mug cannot give templates: a template needs a second instance to transfer to
        assert summary["mug"]["templates"] == 0
        assert any("templates mug: skipped" in m for m in messages)
        # one global weights fit over all categories, used by every template build
        weights = store.get_weights(None)
        assert weights.category is None and weights.n_samples >= MIN_FIT_GRASPS
        assert weights.data["grasps_per_instance"] == 6
        assert len(weights.data["interval"]) == 3
        builds = [j for j in store.list_jobs(kind="templates_build") if j.status == "done"]
        assert builds and all(j.result["weights"] == list(weights.w) for j in builds)
        counts = store.counts()

        messages.clear()
        again = pipeline.run_demo(store, grasps_per_part=1, templates_per_part=4, workers=1,
                                  weight_grasps_per_instance=6, say=messages.append)
        assert again == summary
        assert store.counts() == counts  # nothing planned, segmented or built twice
        assert not any("segmented" in m or "planned" in m or "weights" in m for m in messages)
        assert store.get_weights(None).id == weights.id
