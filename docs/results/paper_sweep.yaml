# The paper preset's sweep (docs/results.md, the presets), in three passes:
#   sweep --preset paper --params-sets docs/results/paper_sweep.yaml --env-types 1 2 3 4 \
#         --seeds 3 --steps 5000 --workers 1
# Every set is over 'defaults', the paper preset's values before the sweep (a YAML merge key).
# Pass 1: one value at a time.
defaults: &before {ga_period: 100, initial_size: 50, max_size: 400, p_hash: 0.8, p_mutation: 0.02}
ga_period_25: {<<: *before, ga_period: 25}
ga_period_50: {<<: *before, ga_period: 50}
ga_period_200: {<<: *before, ga_period: 200}
ga_fraction_0.05: {<<: *before, ga_fraction: 0.05}
ga_fraction_0.5: {<<: *before, ga_fraction: 0.5}
p_crossover_0: {<<: *before, p_crossover: 0.0}
p_crossover_0.5: {<<: *before, p_crossover: 0.5}
p_mutation_0.005: {<<: *before, p_mutation: 0.005}
p_mutation_0.05: {<<: *before, p_mutation: 0.05}
p_mutation_0.1: {<<: *before, p_mutation: 0.1}
initial_size_100: {<<: *before, initial_size: 100}
initial_size_200: {<<: *before, initial_size: 200}
initial_size_400: {<<: *before, initial_size: 400}
no_taxes: {<<: *before, tax_life: 0.0, tax_bid: 0.0}
high_taxes: {<<: *before, tax_life: 0.001, tax_bid: 0.05}
p_hash_0.5: {<<: *before, p_hash: 0.5}
p_hash_0.33: {<<: *before, p_hash: 0.33}
weakest: {<<: *before, replacement: weakest}
# Pass 2: the best of pass 1 together.
i400_m0.1: {<<: *before, initial_size: 400, p_mutation: 0.1}
i400_m0.1_g25: {<<: *before, initial_size: 400, p_mutation: 0.1, ga_period: 25}
i400_m0.1_h0.33: {<<: *before, initial_size: 400, p_mutation: 0.1, p_hash: 0.33}
i400_m0.1_g25_h0.33: {<<: *before, initial_size: 400, p_mutation: 0.1, ga_period: 25, p_hash: 0.33}
i400_s800_m0.1: {<<: *before, initial_size: 400, max_size: 800, p_mutation: 0.1}
# Pass 3: with a store that grows from 400 to 800 rules (the chosen set first).
i400_s800_m0.1_h0.33_g25: {<<: *before, initial_size: 400, max_size: 800, p_mutation: 0.1, p_hash: 0.33, ga_period: 25}
i400_s800_m0.1_h0.33: {<<: *before, initial_size: 400, max_size: 800, p_mutation: 0.1, p_hash: 0.33}
