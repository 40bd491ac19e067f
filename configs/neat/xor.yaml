# NEAT on XOR (Stanley & Miikkulainen 2002, sec. 4.1): Stanley-like settings, not the paper's
# CPPN ones. Used by benchmarks/bench_xor.py and tests/test_neat.py (evolution.neat.xor).
# Tuned on seeds 1000-1039 (40 runs each; benchmark figures are on seeds 0-99): Stanley's
# distance (c1 = c2 = 1, c3 = 0.4, N = 1 below 20 genes, threshold 3), no deletions, Stanley's
# large-population add-link rate 0.3 and add-node 0.03, mutation power 1.0.
pop_size: 150
num_inputs: 2
num_outputs: 1
num_hidden: 0
initial_connection: full
activation_default: sigmoid
activation_options: [sigmoid]
activation_mutate_rate: 0.0
aggregation_default: sum
aggregation_options: [sum]
bias_init_mean: 0.0
bias_init_stdev: 1.0
bias_mutate_power: 1.0
bias_mutate_rate: 0.7
bias_replace_rate: 0.1
weight_init_stdev: 1.0
weight_mutate_power: 1.0
weight_mutate_rate: 0.8
weight_replace_rate: 0.1
enabled_mutate_rate: 0.01
conn_add_prob: 0.3
conn_delete_prob: 0.0
node_add_prob: 0.03
node_delete_prob: 0.0
compatibility_formula: stanley
compatibility_disjoint_coefficient: 1.0
compatibility_weight_coefficient: 0.4
compatibility_small_genome: 20
compatibility_threshold: 3.0
species_fitness_func: max
max_stagnation: 20
species_elitism: 2
elitism: 2
survival_threshold: 0.2
