# RMLGS parameters: the supervisor passes this file to every node; by hand:
#   ros2 run rmlgs_ros world --ros-args --params-file <share>/rmlgs_ros/config/rmlgs.yaml
# Every key here is a declared parameter (test_config checks it); docs/parameters.md says what
# each means. Values here equal the nodes' own defaults. Sections are /**/<node> so that they apply
# in any namespace (the supervisor puts each run in one of its own).
/**:
  ros__parameters:
    seed: 0                       # the run's seed; each node derives its own stream from it
    # The run's variant: every node reads them (the supervisor's --architecture, ...).
    experiment.architecture: hierarchy   # or flat: the world, the trainer and the node flat
    experiment.schedule: holistic        # or modular: LCS-1 and LCS-2 first, then LCS-C
    experiment.credit: immediate         # or bucket_brigade: lcs_c/payment
    experiment.pretrain_steps: 1000      # the modular schedule's first phase
    experiment.population_period: 100    # cycles between population samples
    # The classifier-system engine: LCS-C, LCS-1 and LCS-2 share these (other nodes ignore them).
    lcs.c_bid: 0.1
    lcs.bid1: 1.0
    lcs.bid2: 0.25
    lcs.sigma_bid: 0.075
    lcs.tax_life: 0.0001
    lcs.tax_bid: 0.01
    lcs.initial_strength: 10.0
    lcs.initial_size: 50
    lcs.max_size: 400
    lcs.strength_floor: 0.0
    lcs.p_hash: 0.8
    lcs.covering: true
    lcs.cover_p_hash: 0.0
    lcs.ga_period: 1
    lcs.ga_niche: true
    lcs.ga_fraction: 0.2
    lcs.p_crossover: 1.0
    lcs.p_mutation: 0.02
    lcs.offspring_strength: 1.0
    lcs.replacement: crowding
    lcs.crowding_factor: 3
    lcs.crowding_subpop: 3
    lcs.message_list_size: 16
    lcs.learning: true
    lcs.action_set: true
    lcs.others_punishment: 20.0
    lcs.cover_all_actions: true
    lcs.punish_removes: false
    lcs.protect_experienced: false
    lcs.remove_punished_general: true
    lcs.pay_specificity: false
    lcs.ga_drop_copies: true
    lcs.subsume_after: 20
    lcs.prove_generality: true
    lcs.ga_drop_known_wrong: true
    lcs.remove_known_wrong: false
    rules_file: ''                # start from a saved rule store
    checkpoint.path: ''           # save the rule store here (the supervisor: the report)
    checkpoint.period: 0          # cycles between checkpoints (0: at shutdown only)
    checkpoint.resume: false      # start from the checkpoint if there is one (the supervisor: true)
    max_abs_reward: 1000.0
    world.emergency_distance: 4   # the world's; LCS-C, the flat LCS, the trainer check by it

/**/world:
  ros__parameters:
    steps: 0                      # 0: no limit (the supervisor sets --steps)
    resend_timeout: 0.5           # s without an answer before the pending step is re-sent
    recorders: 0                  # step_record subscribers to wait for (the supervisor: 1)
    checkpoint.path: ''           # the world saved after each step (the supervisor: the report)
    checkpoint.resume: false
    checkpoint.run_step: -1       # the run's records at a restart (the supervisor sets it)
    world.env_type: 1             # 1..4, see docs/architecture.md
    world.width: 20
    world.height: 20
    world.goal: [10, 10]
    world.light_move_probability: 0.5
    world.robot_starts: [0, 0, 19, 0, 0, 19]   # x0, y0, x1, y1, x2, y2

/**/trainer:
  ros__parameters:
    trainer.reward: 3.0
    trainer.punishment: -20.0
    trainer.block: 50
    performance_period: 10        # steps between performance messages (and after the last)
    checkpoint.path: ''           # the counters saved after each step
    checkpoint.resume: false
    checkpoint.run_step: -1       # the run's records at a restart (the supervisor sets it)

/**/lcs_c:
  ros__parameters:
    condition_bits: 5
    action_bits: 1
    cells: 0                      # routes (by route(), as the trainer judges) instead of moving

/**/lcs_1:
  ros__parameters:
    condition_bits: 4
    action_bits: 4
    cells: 1

/**/lcs_2:
  ros__parameters:
    condition_bits: 4
    action_bits: 4
    cells: 2

/**/flat:
  ros__parameters:
    condition_bits: 5
    action_bits: 5                # the 4 move flags and the speed bit (1: two cells)
    cells: 0                      # the speed bit says
