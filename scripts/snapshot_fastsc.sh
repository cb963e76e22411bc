#!/usr/bin/env bash
# The frozen code of docs/results.md's baseline run, 6a969b2, plus only the exact metric-sampling
# speedup of 2026-12-21 (incremental SC, ObjectScorer): `scripts/snapshot_fastsc.sh DIR`. The
# episodes are bit-identical to 6a969b2's (checked on medium/90001, random, 25 m) and several
# times cheaper on extra-large houses. Then: SNAPSHOT=DIR scripts/eval_baselines.sh resumes the
# run (the XL rows first: --methods random,frontier+greedy,oracle --splits xlarge).
set -euo pipefail
cd "$(dirname "$0")/.."
dir=${1:?usage: scripts/snapshot_fastsc.sh DIR}
rev=${FASTSC_REV:-438afed}  # the commit whose metric files are taken
scripts/snapshot.sh "$dir" 6a969b2
git show "$rev:src/scanbot_bringup/scanbot_bringup/core/sc_index.py" > "$dir/scanbot_bringup/core/sc_index.py"
git show "$rev:src/scanbot_bringup/scanbot_bringup/core/metrics.py" > "$dir/scanbot_bringup/core/metrics.py"
git show "$rev:src/scanbot_perception/scanbot_perception/core/tsdf.py" > "$dir/scanbot_perception/core/tsdf.py"
python3 - "$dir/scanbot_bringup/core/episode.py" <<'PY'
import sys
from pathlib import Path
p = Path(sys.argv[1]); s = p.read_text()
a = "        self.observable = gt.observable_object_voxels(scene, self.voxels, self.observability)\n"
b = ("        obj = metrics.object_scores(\n"
     "            self.gt.voxels.centers, self.gt.voxels.instance, om.centres(),\n"
     "            om.instance[: om.size], om.quality[: om.size], self.gt.voxels.voxel_size_m,\n"
     "            observable=self.gt.observable,\n"
     "        )  # fmt: skip")
assert a in s and b in s, "episode.py of 6a969b2 expected"
s = s.replace(a, a + "        self.objects = metrics.ObjectScorer(self.voxels.centers, self.voxels.instance,\n"
              "                                            self.voxels.voxel_size_m, self.observable)\n")
s = s.replace(b, "        obj = self.gt.objects.score(om.centres(), om.instance[: om.size], om.quality[: om.size])")
p.write_text(s)
PY
echo "6a969b2+fastsc" > "$dir/COMMIT"
echo "snapshot of 6a969b2 + the metric-sampling speedup of $rev in $dir"
