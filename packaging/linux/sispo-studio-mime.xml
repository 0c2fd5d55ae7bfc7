<?xml version="1.0" encoding="UTF-8"?>
<!-- shared-mime-info type of SISPO Studio project files (TOML text with schema_version). -->
<mime-info xmlns="http://www.freedesktop.org/standards/shared-mime-info">
  <mime-type type="application/x-sispo-project">
    <comment>SISPO Studio project</comment>
    <sub-class-of type="application/toml"/>
    <sub-class-of type="text/plain"/>
    <generic-icon name="sispo-studio"/>
    <glob pattern="*.sispo" weight="80"/>
  </mime-type>
</mime-info>
