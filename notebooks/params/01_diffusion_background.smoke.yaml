PROFILE: smoke
SEED: 0
TRAIN_STEPS: 12
DDPM_STEPS: 50
INVERSION_KS: [5, 20]
GUIDANCE_SCALES: [0.0, 2.5]
PROMPTS: ["a person walks forward in a circle", "someone waves with the right hand"]
