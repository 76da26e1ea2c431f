<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<package format="1" xmlns="https://wiki.freecad.org/Package_Metadata">
  <name>Shrinkfold</name>
  <description>Design self-folding polystyrene shrink-film shells (4D printing): design scripts as parametric sheets with film and resin bodies.</description>
  <version>0.1.0</version>
  <date>2026-01-01</date>
  <maintainer email="shrinkfold@example.org">shrinkfold developers</maintainer>
  <license file="LICENSE">MIT</license>
  <icon>freecad/shrinkfold/resources/icons/shrinkfold.svg</icon>
  <content>
    <workbench>
      <classname>ShrinkfoldWorkbench</classname>
      <subdirectory>./</subdirectory>
      <freecadmin>0.20</freecadmin>
      <pythonmin>3.11</pythonmin>
    </workbench>
  </content>
</package>
