# A mobile picker heads down picking aisle 2; at step 2 a pallet is dropped at the aisle's
# entrance in front of it. Two forklifts that could help wait in the cross aisles.
name: aisle_2_blocked
map: warehouse_15x10
robots:
  - {id: mobile_1, type: mobile_picker, start: [7, 0],
     plan: [[7, 0], [7, 1], [7, 2], [7, 3], [7, 4], [7, 5], [7, 6]]}
  - {id: forklift_1, type: forklift, start: [1, 1]}
  - {id: forklift_2, type: forklift, start: [13, 8]}
pallets:
  - {id: pallet_stock_1, cell: [0, 9]}
events:
  - step: 2
    drop_pallet: {id: blocker, ahead_of: mobile_1, region: "aisle_*_entrance"}
