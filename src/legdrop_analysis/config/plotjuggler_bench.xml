<?xml version="1.0" encoding="UTF-8"?>
<!-- PlotJuggler layout for the legdrop bench (docs/tools.md): open it with
     plotjuggler -l config/plotjuggler_bench.xml, say yes to the ROS2 Topic
     Subscriber. Tab "live": the force (legdrop/force/wrench, peak-keeping),
     the hip height (legdrop/encoder/joint_state) and the work loop as it
     happens (legdrop/contact: force against compression); tab "drops": each
     drop's energies, maximum compression and peak force per setup
     (legdrop/drop, one point per drop at its touch-down). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="live" containers="1">
   <Container>
    <DockSplitter orientation="-" count="1" sizes="1.000000">
     <DockSplitter orientation="|" count="2" sizes="0.500000;0.500000">
      <DockSplitter orientation="-" count="2" sizes="0.500000;0.500000">
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="/legdrop/force/wrench/wrench/force/z" color="#1f77b4"/>
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="/legdrop/encoder/joint_state/slider/position" color="#1f77b4"/>
        </plot>
       </DockArea>
      </DockSplitter>
      <DockSplitter orientation="-" count="1" sizes="1.000000">
       <DockArea name="...">
        <plot style="Lines" flip_y="false" flip_x="false" mode="XYPlot">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="live work loop: /legdrop/contact/leg effort [N] against position [m]" color="#1f77b4" curve_x="/legdrop/contact/leg/position" curve_y="/legdrop/contact/leg/effort"/>
        </plot>
       </DockArea>
      </DockSplitter>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <Tab tab_name="drops" containers="1">
   <Container>
    <DockSplitter orientation="-" count="1" sizes="1.000000">
     <DockSplitter orientation="|" count="2" sizes="0.500000;0.500000">
      <DockSplitter orientation="-" count="2" sizes="0.500000;0.500000">
       <DockArea name="...">
        <plot style="LinesAndDots" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="/legdrop/drop/spring_only/legdrop drop/e_effective_j" color="#1f77b4"/>
         <curve name="/legdrop/drop/diaphragm/legdrop drop/e_effective_j" color="#d62728"/>
         <curve name="/legdrop/drop/hydraulic_1214H/legdrop drop/e_effective_j" color="#1ac938"/>
         <curve name="/legdrop/drop/hydraulic_1210M/legdrop drop/e_effective_j" color="#ff7f0e"/>
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="LinesAndDots" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="/legdrop/drop/spring_only/legdrop drop/e_loading_j" color="#1f77b4"/>
         <curve name="/legdrop/drop/diaphragm/legdrop drop/e_loading_j" color="#d62728"/>
         <curve name="/legdrop/drop/hydraulic_1214H/legdrop drop/e_loading_j" color="#1ac938"/>
         <curve name="/legdrop/drop/hydraulic_1210M/legdrop drop/e_loading_j" color="#ff7f0e"/>
        </plot>
       </DockArea>
      </DockSplitter>
      <DockSplitter orientation="-" count="2" sizes="0.500000;0.500000">
       <DockArea name="...">
        <plot style="LinesAndDots" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="/legdrop/drop/spring_only/legdrop drop/max_compression_m" color="#1f77b4"/>
         <curve name="/legdrop/drop/diaphragm/legdrop drop/max_compression_m" color="#d62728"/>
         <curve name="/legdrop/drop/hydraulic_1214H/legdrop drop/max_compression_m" color="#1ac938"/>
         <curve name="/legdrop/drop/hydraulic_1210M/legdrop drop/max_compression_m" color="#ff7f0e"/>
        </plot>
       </DockArea>
       <DockArea name="...">
        <plot style="LinesAndDots" flip_y="false" flip_x="false" mode="TimeSeries">
         <range top="1.000000" bottom="0.000000" left="0.000000" right="1.000000"/>
         <limitY/>
         <curve name="/legdrop/drop/spring_only/legdrop drop/peak_force_bw" color="#1f77b4"/>
         <curve name="/legdrop/drop/diaphragm/legdrop drop/peak_force_bw" color="#d62728"/>
         <curve name="/legdrop/drop/hydraulic_1214H/legdrop drop/peak_force_bw" color="#1ac938"/>
         <curve name="/legdrop/drop/hydraulic_1210M/legdrop drop/peak_force_bw" color="#ff7f0e"/>
        </plot>
       </DockArea>
      </DockSplitter>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
   <selected_topics value="/legdrop/force/wrench;/legdrop/encoder/joint_state;/legdrop/contact;/legdrop/drop"/>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <previouslyLoaded_Streamer name="ROS2 Topic Subscriber"/>
 <customMathEquations/>
 <snippets/>
</root>
