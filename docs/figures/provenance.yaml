# Where each shipped figure and its data came from: the command that wrote it (into out/, then
# copied here) and its commit (the tree the command ran on; for a figure made before this file,
# the commit that shipped it, from `git log`). A figure whose commit predates a change to the
# code that computes it may be stale: `git log COMMIT..HEAD -- capsule_model capsule_analysis`
# lists what changed since. tests/test_figures.py holds every file here to an entry.
bifurcation-35-none:
  files: [bifurcation-35-none.png, bifurcation-35-none.csv]
  command: ./capsule sweep bifurcation --frequency 35 --fold none --amplitude 10mN:220mN:1mN --both-directions --out out/b35
  commit: ed059d2705bbb41bb5509b22473d1fcbf186d5e2
bifurcation-35-case5:
  files: [bifurcation-35-case5.png, bifurcation-35-case5.csv]
  command: ./capsule sweep bifurcation --frequency 35 --fold case5 --amplitude 10mN:220mN:1mN --both-directions
  commit: ed059d2705bbb41bb5509b22473d1fcbf186d5e2
bifurcation-45-case5:
  files: [bifurcation-45-case5.png, bifurcation-45-case5.csv]
  command: ./capsule sweep bifurcation --frequency 45 --fold case5 --amplitude 0.010:0.220:0.001 --both-directions
  commit: ec94c3c5b35213ccfcab8f33153b1e1bb0ab3a64
continuation-45Hz:
  files: [continuation-45Hz-branch.png, continuation-45Hz-branch.csv, continuation-45Hz-v_avg_zero_curve.png,
          continuation-45Hz-v_avg_zero_curve.csv]
  command: ./capsule continue --frequency 45 --amplitude 208.4mN --two-parameter 40:48 --json
  commit: 4a4ea31b36c6f1a32109ef263f614fa832ddbf6b
  note: run on this commit plus branch runs (issue 24), whose changes touch neither the model's dynamics nor capsule_analysis/continuation.py
crossing-map-paper-fig2:
  files: [crossing-map-paper-fig2.png, crossing-map-paper-fig2.csv, crossing-map-paper-fig2.npz]
  command: ./capsule sweep crossing-map --fold paper-fig2 --amplitude 186mN:230mN:2mN --frequency 40:48:0.5 --overlay out/continue-45Hz-208.4mN-none/v_avg_zero_curve.csv
  commit: ec94c3c5b35213ccfcab8f33153b1e1bb0ab3a64
  stale: the overlaid V_avg = 0 curve is the one of that commit (43.79-48.0 Hz), not today's (docs/analyses.md)
crossing-probability-case3-45Hz:
  files: [crossing-probability-case3-45Hz.png, crossing-probability-case3-45Hz.csv]
  command: ./capsule sweep crossing-probability --fold case3 --prior default --amplitude 186mN:230mN:2mN --frequency 45 --samples 30 --duration 10 --out out/crossing-probability-case3-45Hz
  commit: 360a7a95378eae69f4ae60c6e1fad1819257b22b
crossing-probability-kick-case3:
  files: [crossing-probability-kick-case3.png, crossing-probability-kick-case3.csv]
  command: ./capsule sweep crossing-probability --closed-loop --fold case3 --prior default --amplitude 180mN:240mN:20mN --frequency 12:22:2 --phase 4.712389 --samples 8 --out out/crossing-probability-kick-case3
  commit: 360a7a95378eae69f4ae60c6e1fad1819257b22b
view_scene:
  files: [../view_scene.png]
  command: python -m capsule_view.render BAG T OUT.png  (BAG a demo bag of that commit, not kept; README "Watching a run in Foxglove")
  commit: 0120bc60eea899b56ae262e76751253fd2b753d1
