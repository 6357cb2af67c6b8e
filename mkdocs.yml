# Documentation site of flexctrl. Build: python -m mkdocs build --strict (tests/test_docs.py does,
# after docs/gen_reference.py has regenerated docs/design-files.md from the design-file schema;
# docs/gen_architecture.py generates docs/architecture.md's import graph and tables from the source tree).
site_name: flexctrl
site_description: Control design for planar robot arms with flexible links and elastic joints
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

theme:
  name: readthedocs
  navigation_depth: 3
  collapse_navigation: false
  highlightjs: false   # code is highlighted at build time by Pygments (css/pygments.css)

extra_css:
  - css/pygments.css
  - css/extra.css

# The build must not depend on the network; MathJax is only fetched by the reader's browser.
extra_javascript:
  - javascripts/mathjax-config.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.superfences

exclude_docs: |
  gen_reference.py
  gen_architecture.py
  hooks/

# Presentation only: Sphinx roles and math of the docstrings -> code and MathJax (see the file).
hooks:
  - docs/hooks/sphinx_markup.py

validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_section_style: table
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            members_order: source
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false
            show_submodules: false

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - Theory: theory.md
  - Numerics: numerics.md
  - Metrics of a run: metrics.md
  - Design-file reference: design-files.md
  - How-to guides:
      - Build a model: howto/models.md
      - Design controllers: howto/controllers.md
      - Simulate on a truth plant: howto/simulate.md
      - Run a robustness study: howto/robustness.md
      - Run a study on Dask: howto/dask.md
      - Design for a stiffness range: howto/robust-design.md
      - Identify the joint stiffness: howto/identification.md
      - Use the command line: howto/cli.md
  - API reference:
      - Overview: api/index.md
      - flexctrl.params: api/flexctrl.params.md
      - flexctrl.errors: api/flexctrl.errors.md
      - Modal core:
          - flexctrl.modal: api/flexctrl.modal.md
          - flexctrl.modal.frequency_equation: api/flexctrl.modal.frequency_equation.md
          - flexctrl.modal.roots: api/flexctrl.modal.roots.md
          - flexctrl.modal.shapes: api/flexctrl.modal.shapes.md
      - Models:
          - flexctrl.models: api/flexctrl.models.md
          - flexctrl.models.lumping: api/flexctrl.models.lumping.md
          - flexctrl.models.link: api/flexctrl.models.link.md
          - flexctrl.models.arm: api/flexctrl.models.arm.md
          - flexctrl.models.arm.layout: api/flexctrl.models.arm.layout.md
          - flexctrl.models.arm.kinematics: api/flexctrl.models.arm.kinematics.md
          - flexctrl.models.arm.energies: api/flexctrl.models.arm.energies.md
          - flexctrl.models.arm.lagrange: api/flexctrl.models.arm.lagrange.md
          - flexctrl.models.arm.dynamics: api/flexctrl.models.arm.dynamics.md
          - flexctrl.models.linearize: api/flexctrl.models.linearize.md
          - flexctrl.models.discretize: api/flexctrl.models.discretize.md
      - Controllers:
          - flexctrl.controllers: api/flexctrl.controllers.md
          - flexctrl.controllers.base: api/flexctrl.controllers.base.md
          - flexctrl.controllers.pd: api/flexctrl.controllers.pd.md
          - flexctrl.controllers.lqr: api/flexctrl.controllers.lqr.md
          - flexctrl.controllers.hinf: api/flexctrl.controllers.hinf.md
          - flexctrl.controllers.shaping: api/flexctrl.controllers.shaping.md
          - flexctrl.controllers.shaping.validation: api/flexctrl.controllers.shaping.validation.md
          - flexctrl.controllers.shaping.kernel: api/flexctrl.controllers.shaping.kernel.md
          - flexctrl.controllers.shaping.zv: api/flexctrl.controllers.shaping.zv.md
          - flexctrl.controllers.shaping.ei: api/flexctrl.controllers.shaping.ei.md
          - flexctrl.controllers.shaping.band: api/flexctrl.controllers.shaping.band.md
          - flexctrl.controllers.shaping.simultaneous: api/flexctrl.controllers.shaping.simultaneous.md
          - flexctrl.controllers.shaping.factory: api/flexctrl.controllers.shaping.factory.md
          - flexctrl.controllers.shaping.core: api/flexctrl.controllers.shaping.core.md
          - flexctrl.controllers.shaping.online: api/flexctrl.controllers.shaping.online.md
          - flexctrl.controllers.shaping.convolution: api/flexctrl.controllers.shaping.convolution.md
          - flexctrl.controllers.shaping.verify: api/flexctrl.controllers.shaping.verify.md
          - flexctrl.controllers.shaping.plots: api/flexctrl.controllers.shaping.plots.md
          - flexctrl.controllers.shaping_plots: api/flexctrl.controllers.shaping_plots.md
          - flexctrl.controllers.mpc: api/flexctrl.controllers.mpc.md
          - flexctrl.controllers.mpc.solution: api/flexctrl.controllers.mpc.solution.md
          - flexctrl.controllers.mpc.checks: api/flexctrl.controllers.mpc.checks.md
          - flexctrl.controllers.mpc.estimators: api/flexctrl.controllers.mpc.estimators.md
          - flexctrl.controllers.mpc.condensed: api/flexctrl.controllers.mpc.condensed.md
          - flexctrl.controllers.mpc.linear: api/flexctrl.controllers.mpc.linear.md
          - flexctrl.controllers.mpc.linear_design: api/flexctrl.controllers.mpc.linear_design.md
          - flexctrl.controllers.mpc.integration: api/flexctrl.controllers.mpc.integration.md
          - flexctrl.controllers.mpc.rti: api/flexctrl.controllers.mpc.rti.md
          - flexctrl.controllers.mpc.ipopt: api/flexctrl.controllers.mpc.ipopt.md
          - flexctrl.controllers.mpc.nonlinear: api/flexctrl.controllers.mpc.nonlinear.md
          - flexctrl.controllers.mpc.nonlinear_design: api/flexctrl.controllers.mpc.nonlinear_design.md
          - flexctrl.controllers.nmpc: api/flexctrl.controllers.nmpc.md
          - flexctrl.controllers.qp: api/flexctrl.controllers.qp.md
          - flexctrl.controllers.riccati: api/flexctrl.controllers.riccati.md
          - flexctrl.controllers.kalman: api/flexctrl.controllers.kalman.md
          - flexctrl.controllers.steady_state: api/flexctrl.controllers.steady_state.md
      - flexctrl.maneuver: api/flexctrl.maneuver.md
      - flexctrl.integrators: api/flexctrl.integrators.md
      - flexctrl.simulation: api/flexctrl.simulation.md
      - flexctrl.performance: api/flexctrl.performance.md
      - Robustness:
          - flexctrl.robustness: api/flexctrl.robustness.md
          - flexctrl.robustness.truth: api/flexctrl.robustness.truth.md
          - flexctrl.robustness.closed_loop: api/flexctrl.robustness.closed_loop.md
          - flexctrl.robustness.interval: api/flexctrl.robustness.interval.md
          - flexctrl.robustness.evaluate: api/flexctrl.robustness.evaluate.md
          - flexctrl.robustness.sweeps: api/flexctrl.robustness.sweeps.md
          - flexctrl.robustness.sweeps.api: api/flexctrl.robustness.sweeps.api.md
          - flexctrl.robustness.sweeps.engine: api/flexctrl.robustness.sweeps.engine.md
          - flexctrl.robustness.sweeps.checks: api/flexctrl.robustness.sweeps.checks.md
          - flexctrl.robustness.sweeps.distributions: api/flexctrl.robustness.sweeps.distributions.md
          - flexctrl.robustness.sweeps.spec: api/flexctrl.robustness.sweeps.spec.md
          - flexctrl.robustness.sweeps.parallel: api/flexctrl.robustness.sweeps.parallel.md
          - flexctrl.robustness.sweeps.worker: api/flexctrl.robustness.sweeps.worker.md
          - flexctrl.robustness.sweeps.shapers: api/flexctrl.robustness.sweeps.shapers.md
          - flexctrl.robustness.sweeps.progress: api/flexctrl.robustness.sweeps.progress.md
          - flexctrl.robustness.structures: api/flexctrl.robustness.structures.md
          - flexctrl.robustness.tuning: api/flexctrl.robustness.tuning.md
          - flexctrl.robustness.tuning_types: api/flexctrl.robustness.tuning_types.md
          - flexctrl.robustness.results: api/flexctrl.robustness.results.md
          - flexctrl.robustness.uncertainty: api/flexctrl.robustness.uncertainty.md
          - flexctrl.robustness.uncertain_analysis: api/flexctrl.robustness.uncertain_analysis.md
          - flexctrl.robustness.uncertain_results: api/flexctrl.robustness.uncertain_results.md
          - flexctrl.robustness.plots: api/flexctrl.robustness.plots.md
          - flexctrl.robustness.loop_analysis: api/flexctrl.robustness.loop_analysis.md
          - flexctrl.robustness.frequency: api/flexctrl.robustness.frequency.md
          - flexctrl.robustness.root_locus: api/flexctrl.robustness.root_locus.md
          - flexctrl.robustness.loop_plots: api/flexctrl.robustness.loop_plots.md
      - Identification:
          - flexctrl.identification: api/flexctrl.identification.md
          - flexctrl.identification.frequencies: api/flexctrl.identification.frequencies.md
          - flexctrl.identification.unknowns: api/flexctrl.identification.unknowns.md
          - flexctrl.identification.link: api/flexctrl.identification.link.md
          - flexctrl.identification.coupled: api/flexctrl.identification.coupled.md
          - flexctrl.identification.model: api/flexctrl.identification.model.md
          - flexctrl.identification.fit: api/flexctrl.identification.fit.md
          - flexctrl.identification.results: api/flexctrl.identification.results.md
          - flexctrl.identification.frf: api/flexctrl.identification.frf.md
          - flexctrl.identification.output_error: api/flexctrl.identification.output_error.md
          - flexctrl.identification.stability: api/flexctrl.identification.stability.md
          - flexctrl.identification.data: api/flexctrl.identification.data.md
          - flexctrl.identification.report: api/flexctrl.identification.report.md
      - Design files:
          - flexctrl.design: api/flexctrl.design.md
          - flexctrl.design.schema: api/flexctrl.design.schema.md
          - flexctrl.design.loader: api/flexctrl.design.loader.md
          - flexctrl.design.builders: api/flexctrl.design.builders.md
          - flexctrl.design.studies: api/flexctrl.design.studies.md
          - flexctrl.design.limits: api/flexctrl.design.limits.md
          - flexctrl.design.feasibility: api/flexctrl.design.feasibility.md
          - flexctrl.design.validation: api/flexctrl.design.validation.md
      - Report:
          - flexctrl.report: api/flexctrl.report.md
          - flexctrl.report.compute: api/flexctrl.report.compute.md
          - flexctrl.report.runs: api/flexctrl.report.runs.md
          - flexctrl.report.shapers: api/flexctrl.report.shapers.md
          - flexctrl.report.loops: api/flexctrl.report.loops.md
          - flexctrl.report.robust: api/flexctrl.report.robust.md
          - flexctrl.report.uncertainty: api/flexctrl.report.uncertainty.md
          - flexctrl.report.findings: api/flexctrl.report.findings.md
          - flexctrl.report.markdown: api/flexctrl.report.markdown.md
          - flexctrl.report.markdown_studies: api/flexctrl.report.markdown_studies.md
          - flexctrl.report.summary: api/flexctrl.report.summary.md
          - flexctrl.report.files: api/flexctrl.report.files.md
          - flexctrl.report.names: api/flexctrl.report.names.md
          - flexctrl.report.encode: api/flexctrl.report.encode.md
      - flexctrl.io: api/flexctrl.io.md
      - flexctrl.jsonio: api/flexctrl.jsonio.md
      - flexctrl.output: api/flexctrl.output.md
      - flexctrl.plotting: api/flexctrl.plotting.md
      - flexctrl.seed: api/flexctrl.seed.md
      - flexctrl.cli: api/flexctrl.cli.md
