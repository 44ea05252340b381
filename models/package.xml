<?xml version="1.0"?>
<!-- Drake package holding every model drake-mm loads; resolved as package://drake_mm_models/... -->
<package format="2">
  <name>drake_mm_models</name>
  <version>0.1.0</version>
  <description>Mobile base, UR5e (official DH), parallel gripper, table and object for drake-mm.</description>
  <maintainer email="drake-mm@example.org">drake-mm developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
