# Table I's "VD+MPPI (learned scorer)" column (conf/table/paper.yaml, on the VD models): the
# mppi preset scored on dynamics and a map learned from the dataset alone (vdiff.dynamics;
# knows none); the learned wall is the level-0.1 set of the blurred visited grid, along
# which a simulated move slides (contact=smooth).
# {dynamics}: the released dynamics model of the evaluated model's budget and maze
# (releases/<budget>/<maze>/dynamics/seed0.safetensors); eval.planner.scorer.dynamics=PATH names
# another.
# per_maze: chosen per maze (docs/usage.md "Where the closed loop loses"); a maze without an
# entry is refused. U-Maze's grid is blurred wider; Medium's open rooms are filled (their
# centres, which the expert steers round), its wall is the grid's straight edge, its plans
# pass the corner in sight on the way to a goal round a wall (waypoint=sight), ties go to the
# rollout nearest along the map, and it replans from noise where the particle left its plan
# (cold_stall); Large takes Medium's waypoints and ties.
extends: mppi
eval:
  planner:
    name: learned
    scorer: {kind: learned, dynamics: "{dynamics}", contact: smooth, contact_level: 0.1}
per_maze:
  umaze:
    eval: {planner: {scorer: {contact_sigma: 2.0}}}
  medium:
    eval:
      planner:
        scorer: {contact_level: 0.5, fill_holes: 1.0, tie_break: geodesic}
        replan: {cold_stall: 0.5}
        goals: {waypoint: sight}
  large:
    eval: {planner: {scorer: {tie_break: geodesic}, goals: {waypoint: sight}}}
