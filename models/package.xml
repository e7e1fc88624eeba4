<?xml version="1.0"?>
<package format="2">
  <name>vhgrasp_models</name>
  <version>0.1.0</version>
  <description>ARMAR-6 (torso, head camera, right arm, underactuated five-finger hand) authored from
    published figures for the vhgrasp simulation; scenes; the shipped grasp scorer.</description>
  <maintainer email="vhgrasp@example.org">vhgrasp developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
