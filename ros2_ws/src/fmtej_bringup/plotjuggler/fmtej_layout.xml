<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout: the end-effector against its reference and the command, from
     fmtej/controller_state (fmtej_interfaces/ControllerState: each field by its name).
     Load it with File > Load layout, live (ROS2 Topic Subscriber) or on a bag. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="fmtej" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.4;0.3;0.3" count="3">
     <DockArea name="end-effector y (m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <curve name="/fmtej/controller_state/y_des" color="#d62728"/>
       <curve name="/fmtej/controller_state/y" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="shoulder torque (N m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <curve name="/fmtej/controller_state/tau_cmd" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="fuzzy gains">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <curve name="/fmtej/controller_state/d1" color="#9467bd"/>
       <curve name="/fmtej/controller_state/d2" color="#8c564b"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
   <selected_topics>
    <topic name="/fmtej/controller_state"/>
   </selected_topics>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
