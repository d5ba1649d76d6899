# Documentation site: `make docs` builds it (strictly) into site/. Everything it uses
# is installed by the `docs` extra of pyproject.toml, so the build needs no network;
# the built pages load highlight.js (built-in theme) and MathJax from a CDN when viewed.
site_name: jaxpbr
site_description: Physically based shading research in JAX
docs_dir: docs
strict: true
# Build helpers kept next to the pages they serve, not pages themselves.
exclude_docs: |
  *.py

theme:
  name: readthedocs
  highlightjs: true
  navigation_depth: 3

nav:
  - Home: index.md
  - Conventions: conventions.md
  - Derivations: derivations.md
  - Results: results.md
  - Split-sum error: ibl_error.md
  - Rendering: rendering.md
  - Inverse rendering: inverse.md
  - Compilation cache: compilation_cache.md
  - Compile time: compile_time.md
  - Error handling: error_handling.md
  - Changelog: changelog.md
  - API:
      - jaxpbr.brdf: api/brdf.md
      - jaxpbr.sampling: api/sampling.md
      - jaxpbr.color: api/color.md
      - jaxpbr.envmap: api/envmap.md
      - jaxpbr.exposure: api/exposure.md
      - jaxpbr.ibl: api/ibl.md
      - jaxpbr.ltc: api/ltc.md
      - jaxpbr.io: api/io.md
      - jaxpbr.tonemap: api/tonemap.md
      - jaxpbr.fit: api/fit.md
      - jaxpbr.inverse: api/inverse.md
      - jaxpbr.raster: api/raster.md
      - jaxpbr.raster.texture: api/texture.md
      - jaxpbr.render: api/render.md
      - jaxpbr.render.deferred: api/deferred.md
      - jaxpbr.render.shadow: api/shadow.md
      - jaxpbr.gltf: api/gltf.md
      - jaxpbr.compilation: api/compilation.md

# mkdocs serve rebuilds when the docstrings or the benchmark figures change.
watch:
  - jaxpbr
  - benchmarks

validation:
  omitted_files: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - pymdownx.superfences
  # LaTeX in pages and docstrings: $...$, $$...$$, \(...\), \[...\]; rendered by
  # MathJax (configured in docs/js/mathjax-config.js).
  - pymdownx.arithmatex:
      generic: true
  # `--8<-- "benchmarks/README.md"` includes a repository file (results.md); a missing
  # file fails the build.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - js/mathjax-config.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # Docstrings write maths and cross-references as reST; see that file.
            extensions:
              - docs/_griffe_rest.py:RestMarkup
            docstring_style: google
            docstring_section_style: list
            show_signature: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            show_source: false
            show_bases: true
            filters: ["!^_"]
