# @package hydra.help
# --help of a recipe: its own config groups only (torchrl_maple.cli.app.recipe_groups).
app_name: ${hydra.job.name}
header: |
  ${hydra.help.app_name} (torchrl_maple recipe; run directory: outputs/${hydra.job.name}/<time>/)
footer: |
  Use --cfg job to print the composed config (--resolve to resolve interpolations),
  --hydra-help for hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups of this recipe (group=option; +group=option to add one) ==

  ${recipe_groups:}
  == Config ==
  Override anything in the config (foo.bar=value)

  $CONFIG

  ${hydra.help.footer}
