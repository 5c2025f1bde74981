# MicroHand-v0 on the built-in object 'a' (µm, µN, rad).
# gym.make("MicroHand-v0", config="configs/env/a.yaml", **overrides)
object: a  # built-in name or object file
n_samples: 148  # contour samples l
finger_radius: 35.0  # µm
mu: 0.3  # 1
pull_off: 1.0  # µN
max_push: 10.0  # µN
hold_wrench: 0.4  # µN
substrate_pull_off: 1.0  # µN
clearance: 2.0  # µm
vertex_margin: 2.0  # µm
substrate_band: 2.0  # µm
detach_distance: null  # µm (null = finger_radius)
w_rot: 0.01  # 1 (rotation cost w_rot·ρ·|Δθ|, µm)
detours: true  # attach paths keep 2r from the other fingers too (false: around the part alone)
goal_range: [-3.141592653589793, 3.141592653589793]  # rad, θ_goal ~ uniform(low, high)
goal_tolerance: 1.0e-6  # rad
reward_mode: dense  # sparse | dense | planner
travel_weight: 1.0  # reward per ρ of cost
progress_weight: 1.0  # reward per rad
success_bonus: 10.0  # reward
drop_penalty: 10.0  # reward
infeasible_action: terminate  # terminate | noop
infeasible_penalty: 0.1  # reward (noop)
gamma: 0.99  # 1 (planner shaping)
no_plan_potential: -10.0  # ρ of cost-to-go
max_episode_steps: 200  # steps
