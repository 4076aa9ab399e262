"""codegen: manifests -> modelDescription.xml (FMI 2.0 and 3.0), C glue, compiled FMUs."""

from codegen.build import BuildError, build_fmus
from codegen.manifest import Manifest, ManifestError, Variable, load_manifest

__all__ = ["BuildError", "Manifest", "ManifestError", "Variable", "build_fmus", "load_manifest"]
