"""The on-disk dataset format (docs/dataset_format.md): writer, validating reader, original-format reader."""

from ropose.dataset.reader import Frame, SplitReader, open_split
from ropose.dataset.schema import FORMAT_VERSION, DatasetMetadata, Manifest
from ropose.dataset.writer import SplitWriter

__all__ = ["FORMAT_VERSION", "DatasetMetadata", "Frame", "Manifest", "SplitReader", "SplitWriter", "open_split"]
