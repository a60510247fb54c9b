# Randomized geometry: a new corridor with gaps every episode, drawn from the episode seed.
name: gap_corridor
family: gap_corridor
description: >
  A service corridor 12-20 m long and 1.6-3.2 m wide, narrowed in 1-3 places (a box from either
  wall, a pillar, or a cross wall with an opening), every gap at least 0.8 m wide. Walkers come the
  other way, a slower one goes the robot's way, and in half the layouts a service cart comes the
  other way. Each episode seed draws its own layout (jppd_core/layouts.py); a seed always draws the
  same one.
world:
  # The generator replaces size, props and walls per episode, and the robot's start and goal and
  # populations 0-2's regions (and 0 and 2's counts); the values below are a placeholder layout
  # (checked like any scenario). Tune the family here: e.g. --set world.layout.width=[1.2,2.0].
  layout:
    generator: gap_corridor
    length: [12, 20]      # [m] corridor length
    width: [1.6, 3.2]     # [m] corridor width
    narrowings: [1, 3]    # how many (box, pillar or cross wall), at least 2.5 m apart
    oncoming: [1, 5]      # walkers of population 0
    cart_share: 0.5       # share of layouts with the cart (population 2)
  size: [16, 2.4]
robot:
  kinematics: holonomic
  radius: 0.2
  max_speed: 1.0
  max_accel: 1.5
  start: {rect: {min: [0.6, 0.4], max: [1.2, 2.0]}}
  goal: {rect: {min: [14.8, 0.4], max: [15.4, 2.0]}}
  min_start_goal_distance: 12.0
  keep_clear_radius: 2.5
participants:
  populations:
    - name: oncoming          # count, start and goal drawn per episode
      class: pedestrian
      count: 3
      behaviour: corridor_following
      start: {min: [8.8, 0.4], max: [15.4, 2.0]}
      goal: {min: [0.4, 0.4], max: [1.0, 2.0]}
      spawn_time: [0.0, 12.0]
      at_goal: leave
      inattentive_share: 0.15
    - name: same_way          # start and goal drawn per episode
      class: pedestrian
      count: 1
      behaviour: stop_go
      speed: [0.4, 0.8]
      start: {min: [3.0, 0.4], max: [6.0, 2.0]}
      goal: {min: [15.0, 0.4], max: [15.6, 2.0]}
      at_goal: leave
    - name: service_cart      # count (0 or 1), start and goal drawn per episode
      class: cart
      count: 1
      behaviour: yielding
      start: {min: [8.8, 0.4], max: [15.4, 2.0]}
      goal: {min: [0.4, 0.4], max: [1.0, 2.0]}
      spawn_time: [0.0, 8.0]
      at_goal: leave
sensors:
  lidar: {beams: 450, range_min: 0.03, range_max: 12.0, noise_std: 0.01}
episode:
  control_period: 0.1
  substeps: 10
